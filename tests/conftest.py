import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="module")
def one_torch_thread():
    """One intra-op torch thread: the test machine's two cores are shared, and oversubscription stalls torch."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def dataset_factory(tmp_path_factory):
    """make_dataset(**kwargs) -> root of a synthetic dataset (tests.dataset_factories.make_dataset), built once per
    set of arguments in the session: treat it as read-only."""
    from tests.dataset_factories import make_dataset

    built = {}

    def factory(**kwargs):
        key = tuple(sorted(kwargs.items()))
        if key not in built:
            built[key] = make_dataset(tmp_path_factory.mktemp("dataset") / "ds", **kwargs)
        return built[key]

    return factory
