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
