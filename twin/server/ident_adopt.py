"""Adopting an identification run's fit as a new parameter version.

A done run's result says whether its fit is usable (``usable``, ``unusable_reasons``:
:func:`twin.ident.usability.judge`, set when the run finished). An unusable fit is
refused (:class:`AdoptRefused`, the API's 409 with the reasons) unless forced; a forced
adoption says so in the version's note and in the run's ``info["adopted"]``.
"""

from __future__ import annotations

from twin.server.ident_runs import IdentRunManager, RunConflict
from twin.server.timestamps import utc_iso


class AdoptRefused(Exception):  # noqa: N818 (the name the route uses)
    """The fit is unusable and the request did not force it (409)."""

    def __init__(self, run_id: str, reasons: list[str]):
        self.reasons = list(reasons)
        super().__init__(f"run {run_id}: its fit is not usable ({'; '.join(self.reasons)}); "
                         'adopt it anyway with {"force": true}')


def adopt(manager: IdentRunManager, store, run_id: str, force: bool = False) -> dict:
    """Put run ``run_id``'s fitted c and d into force; the new version's ``to_dict()``
    with ``forced`` (whether an unusable fit was adopted) and ``run``.

    Raises :class:`~twin.server.ident_runs.UnknownRunError`, :class:`RunConflict` (not
    done), :class:`AdoptRefused`, or :class:`~twin.errors.InputError` (the store refused
    the set, not valid or not physically admissible, :func:`twin.params.check_admissible`,
    even when forced: nothing changes).
    """
    run = manager.get(run_id)
    if run["status"] != "done":
        raise RunConflict(f"run {run_id} is {run['status']}: only a finished run can be "
                          "adopted")
    values = manager.adoptable_values(run_id)
    result = run["result"] or {}
    reasons = list(result.get("unusable_reasons") or [])
    usable = bool(result.get("usable")) and not reasons
    if not usable and not force:
        raise AdoptRefused(run_id, reasons or ["no verdict on its fit"])
    forced = not usable
    note = f"adopted from identification run {run_id}"
    if forced:
        note += f" (forced, the fit unusable: {'; '.join(reasons)})"
    version = store.update(values, note)
    manager.note_adopted(run_id, {"version": version.number, "forced": forced,
                                  "reasons": reasons, "utc": utc_iso()})
    return {**version.to_dict(), "forced": forced, "run": run_id}
