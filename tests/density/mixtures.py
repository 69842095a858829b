"""A known 2-D density shared by the flow and RND tests: a dense and a sparse region."""

import torch

DENSE, SPARSE = torch.tensor([0.0, 0.0]), torch.tensor([4.0, 4.0])


def dense_sparse_mixture(n: int, generator: torch.Generator) -> torch.Tensor:
    """90% of the mass in a tight Gaussian at (0, 0), 10% in a broad one at (4, 4)."""
    dense = torch.rand(n, generator=generator) < 0.9
    tight = DENSE + 0.3 * torch.randn(n, 2, generator=generator)
    broad = SPARSE + 1.5 * torch.randn(n, 2, generator=generator)
    return torch.where(dense[:, None], tight, broad)
