"""The tested torch / torchrl pair loads TorchRL's C++ extension, so prioritised replay works."""

import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer


def test_the_cpp_extension_loads():
    import torchrl._torchrl as ext  # "undefined symbol" with torch 2.13 and torchrl 0.15

    assert hasattr(ext, "SumSegmentTreeFp32")


def test_a_prioritised_sampler_samples_by_priority():
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(100), sampler=PrioritizedSampler(100, alpha=1.0, beta=1.0), batch_size=2000
    )
    index = rb.extend(TensorDict({"x": torch.arange(10.0)}, [10]))
    priority = torch.zeros(10)
    priority[3] = 1.0
    rb.update_priority(index, priority + 1e-9)
    sample = rb.sample()
    assert float((sample["x"] == 3).float().mean()) > 0.99
