"""The BLAS thread limit (twin/blas.py, config/cli.toml [compute] blas_threads): applied in
this process, in a benchmark pool's workers, and refused when the setting is bad."""

from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from twin.blas import limit_blas_threads
from twin.cli_settings import load_cli_settings
from twin.errors import InputError


def blas_threads() -> set[int]:
    np.linalg.svd(np.ones((4, 4)))  # BLAS is loaded
    return {p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}


def test_the_limit_applies_in_this_process():
    configured = load_cli_settings()["compute"]["blas_threads"]
    try:
        limit_blas_threads(2)
        assert blas_threads() == {2}
    finally:
        limit_blas_threads()
    assert blas_threads() == {configured}


@pytest.mark.integration
def test_a_pool_worker_started_with_it_runs_the_configured_threads():
    configured = load_cli_settings()["compute"]["blas_threads"]
    limit_blas_threads(2)  # the parent's own limit is not what the workers get
    try:
        with ProcessPoolExecutor(1, initializer=limit_blas_threads) as pool:
            assert pool.submit(blas_threads).result(timeout=60) == {configured}
    finally:
        limit_blas_threads()


def test_a_bad_setting_is_refused_naming_it(tmp_path):
    bad = tmp_path / "cli.toml"
    bad.write_text('schema = "multi-twin.cli.v1"\n[progress]\ninterval_s = 5.0\n'
                   '[bus]\nno_data_warning_s = 5.0\n[compute]\nblas_threads = 0\n')
    with pytest.raises(InputError, match="blas_threads"):
        load_cli_settings(bad)
