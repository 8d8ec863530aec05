import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))


@pytest.fixture(scope="session", autouse=True)
def _single_thread_torch():
    # pytorch-kinematics IK on 2 shared cores is 5-15x faster single-threaded (robot/README.md).
    import torch

    torch.set_num_threads(1)


@pytest.fixture(scope="session", autouse=True)
def _scene_cache_in_tmp(tmp_path_factory):
    # Settled scenes are cached on disk (grasp_bench/scene/cache.py); tests, and the CLI subprocesses
    # they start, must not write into the user's ~/.cache.
    os.environ["GRASP_BENCH_CACHE"] = str(tmp_path_factory.mktemp("grasp-bench-cache"))


@pytest.fixture(scope="session")
def delicate():
    from grasp_bench.scene.object_set import load_object_set

    return load_object_set("delicate")


@pytest.fixture(scope="session")
def antipodal_two_attempts(tmp_path_factory):
    """Scene 0, seed 0 of the delicate suite with `antipodal`, two attempts, made on this machine: the
    reference that the replay and recording tests must reproduce. Committed rows cannot serve: they are
    bit-exact only on the CPU kernels they were recorded on (docs/seeds.md, "Same seed, other CPU")."""
    from grasp_bench.config import BenchConfig, with_overrides
    from grasp_bench.policies.registry import make_policy
    from grasp_bench.protocol.runner import RunConfig, run_suite

    out = tmp_path_factory.mktemp("antipodal-two-attempts")
    bench = with_overrides(BenchConfig(), {"protocol.max_attempts": 2})
    run_suite(make_policy("antipodal"), RunConfig(policy="antipodal", seeds=(0,), scenes=(0,), bench=bench), out)
    return out
