"""``TypedOneHotCategorical``: torchrl's ``OneHotCategorical`` with samples of a chosen dtype."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Optional

import torch
from torchrl.modules import OneHotCategorical


class TypedOneHotCategorical(OneHotCategorical):
    """torchrl's ``OneHotCategorical`` whose samples and mode have ``dtype``.

    torchrl's samples are ``int64`` whatever the action spec says; envs whose one-hot
    spec is ``bool`` (a ``OneHot()`` default, or ``ActionDiscretizer``) index with the
    action and misread an ``int64`` one-hot. The builders pass the spec's dtype here
    (``ProbabilisticActor(distribution_kwargs={"dtype": spec.dtype})``), which is cheaper
    than ``safe=True`` projection. ``log_prob`` accepts any dtype.

    Example:
        >>> import torch
        >>> TypedOneHotCategorical(logits=torch.zeros(2, 4), dtype=torch.bool).sample().dtype
        torch.bool
    """

    def __init__(self, logits: Optional[torch.Tensor] = None, probs: Optional[torch.Tensor] = None,
                 dtype: torch.dtype = torch.int64, **kwargs) -> None:
        super().__init__(logits=logits, probs=probs, **kwargs)
        self.sample_dtype = dtype

    def sample(self, sample_shape: Optional[torch.Size | Sequence] = None) -> torch.Tensor:
        return super().sample(torch.Size() if sample_shape is None else sample_shape).to(self.sample_dtype)

    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        return super().log_prob(value if value.is_floating_point() else value.to(torch.uint8))

    @property
    def mode(self) -> torch.Tensor:
        return super().mode.to(self.sample_dtype)
