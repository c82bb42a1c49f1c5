"""System identification of the bearing B_s (paper, section 4).

Stepped-sine plan (:mod:`.plan`), orthogonal correlation with step detection from the
data (:mod:`.correlation`), gray-box fit of eq. (5) (:mod:`.fit`), recordings
(:mod:`.records`), synthetic recordings from the model (:mod:`.synth`). A plain
numpy/scipy library on top of :mod:`twin.model`.
"""

from twin.ident.config import load_config
from twin.ident.correlation import Response, Window, correlate, estimate, find_windows
from twin.ident.fit import PARAM_NAMES, FitResult, ResponseModel, fit
from twin.ident.plan import Plan, Step, make_plan, plan_for_model
from twin.ident.records import IdentData, from_columns, read

__all__ = ["PARAM_NAMES", "FitResult", "IdentData", "Plan", "Response", "ResponseModel",
           "Step", "Window", "correlate", "estimate", "find_windows", "fit", "from_columns",
           "load_config", "make_plan", "plan_for_model", "read"]
