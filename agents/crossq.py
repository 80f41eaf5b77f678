"""CrossQ (sb3-contrib) on Dict observations, so that it learns with HER as SAC and TQC do.

sb3-contrib's CrossQ offers an ``MlpPolicy`` only, and its update joins a batch's observations
and next observations with ``th.cat`` in one pass through the critics (so that Batch Renorm
sees both), which fails on the dicts a HER buffer samples. Here:

- ``MultiInputPolicy`` is CrossQ's policy behind SB3's ``CombinedExtractor``, as SAC's is;
- `DictCrossQ` is CrossQ whose update receives each sampled dict as a `JoinableObs`, a dict that
  ``th.cat`` joins key by key. Everything else is sb3-contrib's CrossQ. A saved model loads with
  ``sb3_contrib.CrossQ.load`` too (the RL Zoo's loader) where this package is importable (its
  policy class is this module's) and acts; loaded so, it cannot go on learning on HER.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch as th
from sb3_contrib import CrossQ
from sb3_contrib.crossq.policies import CrossQPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor

__all__ = ["DictCrossQ", "JoinableObs", "MultiInputPolicy"]


class JoinableObs(dict):
    """A dict of tensors that ``th.cat`` joins key by key into another `JoinableObs`.

    Every item of the joined list must be a `JoinableObs` (torch refuses a plain dict before it
    asks this class), all with the same keys; other torch functions are not defined on it.
    """

    @classmethod
    def __torch_function__(cls, func: Any, types: Any, args: tuple = (), kwargs: dict | None = None) -> Any:
        kwargs = kwargs or {}
        if func is not th.cat:
            return NotImplemented
        parts = args[0] if args else kwargs.pop("tensors")
        rest = args[1:]
        keys = list(parts[0])
        for part in parts:
            if list(part) != keys:
                raise TypeError(f"th.cat of observation dicts needs dicts with the keys {keys}, got {list(part)}")
        return cls({k: th.cat([part[k] for part in parts], *rest, **kwargs) for k in keys})


class MultiInputPolicy(CrossQPolicy):
    """CrossQ's policy on Dict observations: SB3's ``CombinedExtractor`` before its Batch Renorm MLPs."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor,
                 **kwargs: Any) -> None:
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)


class DictCrossQ(CrossQ):
    """sb3-contrib's CrossQ with ``MultiInputPolicy``, whose update takes dict samples (HER's)."""

    policy_aliases: ClassVar[dict[str, type]] = {**CrossQ.policy_aliases, "MultiInputPolicy": MultiInputPolicy}

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """CrossQ's update, with each sampled batch's observation dicts made `JoinableObs`."""
        buffer = self.replay_buffer
        sample = buffer.sample  # type: ignore[union-attr]

        def joinable_sample(*args: Any, **kwargs: Any) -> Any:
            data = sample(*args, **kwargs)
            if not isinstance(data.observations, dict):
                return data
            return data._replace(observations=JoinableObs(data.observations),
                                 next_observations=JoinableObs(data.next_observations))

        buffer.sample = joinable_sample  # type: ignore[union-attr,method-assign]
        try:
            super().train(gradient_steps, batch_size)
        finally:
            del buffer.sample  # type: ignore[union-attr]
