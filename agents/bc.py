"""Behaviour cloning: fit the actor of an SB3 model to an expert's actions.

A small routine written against SB3's policy classes (the ``imitation`` library pins older
gymnasium and SB3 releases). Stochastic actors (SAC, TQC, CrossQ, PPO) are fitted by maximum likelihood
of the expert's actions, which fits the spread of their actions as well as the mean (for a
deterministic expert it shrinks the spread, so RL fine-tuning starts by exploring close to the
expert); TD3's deterministic actor by the mean squared error. Either way the reported loss is the mean squared error between the actor's
deterministic action and the expert's, in the normalised action space [-1, 1].
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import torch as th

__all__ = ["actor_of", "bc_pretrain", "deterministic_actions", "bc_losses", "has_batch_norm"]

_EDGE = 1e-3  # expert actions are kept this far inside [-1, 1] for the squashed Gaussian's log-likelihood


def _squashed_gaussian(model: Any) -> bool:
    """Whether ``model``'s actor is SAC's squashed Gaussian (SAC, TQC, CrossQ and their subclasses)."""
    actor = getattr(model, "actor", None)
    return hasattr(actor, "get_action_dist_params") and hasattr(actor, "action_dist")


def has_batch_norm(model: Any) -> bool:
    """Whether ``model``'s policy normalises by batch statistics in training mode (CrossQ's Batch Renorm)."""
    from sb3_contrib.common.torch_layers import BatchRenorm

    return any(isinstance(m, (BatchRenorm, th.nn.modules.batchnorm._BatchNorm)) for m in model.policy.modules())


def actor_of(model: Any) -> tuple[list[th.nn.Parameter], Callable[[Any], th.Tensor]]:
    """The parameters of ``model``'s actor and a function from observation tensors to actions."""
    name = type(model).__name__
    if _squashed_gaussian(model):
        return list(model.actor.parameters()), lambda obs: model.actor(obs, deterministic=True)
    if name == "TD3":
        return list(model.actor.parameters()), model.actor
    if name == "PPO":
        return (list(model.policy.parameters()),
                lambda obs: model.policy.get_distribution(obs).distribution.mean)
    raise ValueError(f"behaviour cloning supports SAC, TQC, CrossQ, TD3 and PPO, not {name}")


def bc_losses(model: Any, obs: Any, target: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """(training loss, MSE of the deterministic action) for a batch of observation tensors."""
    name = type(model).__name__
    if _squashed_gaussian(model):
        mean, log_std, _ = model.actor.get_action_dist_params(obs)
        dist = model.actor.action_dist.proba_distribution(mean, log_std)
        nll = -dist.log_prob(target.clamp(-1 + _EDGE, 1 - _EDGE)).mean()
        return nll, th.nn.functional.mse_loss(th.tanh(mean), target)
    if name == "PPO":
        dist = model.policy.get_distribution(obs)
        mse = th.nn.functional.mse_loss(dist.distribution.mean, target)
        return -dist.log_prob(target).mean(), mse
    _, forward = actor_of(model)
    mse = th.nn.functional.mse_loss(forward(obs), target)
    return mse, mse


def deterministic_actions(model: Any, observations: dict[str, np.ndarray]) -> np.ndarray:
    """The actor's deterministic actions for a batch of (already normalised) observations, as it
    acts (the policy in eval mode: Batch Renorm by its running statistics, which it leaves alone)."""
    _, forward = actor_of(model)
    model.policy.set_training_mode(False)
    obs_t, _ = model.policy.obs_to_tensor(observations)
    with th.no_grad():
        return forward(obs_t).cpu().numpy()


def bc_pretrain(model: Any, observations: dict[str, np.ndarray], actions: np.ndarray, epochs: int = 50,
                batch_size: int = 256, learning_rate: float = 1e-3, seed: int = 0) -> list[float]:
    """Fit the actor to ``actions`` on ``observations`` (as the model sees them); the MSE per epoch.

    The MSE is that of the deterministic action, averaged over the epoch's batches as they are
    fitted; for a policy with batch normalisation (CrossQ) it is the eval-mode actor's on all the
    data after each epoch instead, since in training mode each batch is normalised by its own
    statistics. A last batch of one row is fitted with the one before (its variance is undefined).
    For TD3 the target actor is set to the fitted actor afterwards.
    """
    actions = np.asarray(actions, dtype=np.float32)
    n = actions.shape[0]
    if n == 0:
        raise ValueError("behaviour cloning needs at least one transition; the demonstrations are empty")
    for key, value in observations.items():
        if len(value) != n:
            raise ValueError(f"observations[{key!r}] has {len(value)} rows, actions have {n}")
    if epochs < 1 or batch_size < 1 or not learning_rate > 0:
        raise ValueError(f"epochs={epochs}, batch_size={batch_size}, learning_rate={learning_rate} must be positive")
    params, forward = actor_of(model)
    obs_t, _ = model.policy.obs_to_tensor({k: np.asarray(v, dtype=np.float32) for k, v in observations.items()})
    target = th.as_tensor(actions.clip(-1.0, 1.0), device=model.device)
    optimizer = th.optim.Adam(params, lr=learning_rate)
    rng = np.random.default_rng(seed)
    bounds = list(range(0, n, batch_size)) + [n]
    if len(bounds) > 2 and bounds[-1] - bounds[-2] == 1:
        del bounds[-2]
    batch_norm = has_batch_norm(model)
    if batch_norm and n < 2:
        raise ValueError(f"behaviour cloning of a batch-normalised actor needs at least 2 transitions, got {n}")
    losses = []
    try:
        for _ in range(epochs):
            model.policy.set_training_mode(True)
            order = th.as_tensor(rng.permutation(n), device=model.device)
            total = 0.0
            for start, stop in zip(bounds[:-1], bounds[1:]):
                idx = order[start:stop]
                batch = {k: v[idx] for k, v in obs_t.items()} if isinstance(obs_t, dict) else obs_t[idx]
                loss, mse = bc_losses(model, batch, target[idx])
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
                total += float(mse.detach()) * len(idx)
            if batch_norm:  # the actor as it acts, on the tensors of every row
                model.policy.set_training_mode(False)
                with th.no_grad():
                    losses.append(float(th.nn.functional.mse_loss(forward(obs_t), target)))
            else:
                losses.append(total / n)
    finally:
        model.policy.set_training_mode(False)
    if type(model).__name__ == "TD3":
        model.actor_target.load_state_dict(model.actor.state_dict())
    return losses
