"""Policies for the agents beyond SB3's own, named in a hyperparameter file by their dotted name
(``policy: agents.policies.LayerNormCriticPolicy``).

``LayerNormCriticPolicy``: SAC's ``MultiInputPolicy`` whose critics put a layer normalisation
after each hidden layer, before the activation, as RLPD does (Ball et al., 2023): it keeps the
critics' values from running away when they learn from data the policy did not collect, such as
demonstrations.
"""

from __future__ import annotations

from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.sac.policies import MultiInputPolicy
from torch import nn

__all__ = ["LayerNormCriticPolicy", "layer_norm_mlp"]


def layer_norm_mlp(input_dim: int, net_arch: list[int], activation_fn: type[nn.Module]) -> nn.Sequential:
    """Linear, LayerNorm, activation for each hidden width in ``net_arch``, then a linear output of 1."""
    layers: list[nn.Module] = []
    last = input_dim
    for width in net_arch:
        layers += [nn.Linear(last, width), nn.LayerNorm(width), activation_fn()]
        last = width
    layers.append(nn.Linear(last, 1))
    return nn.Sequential(*layers)


class LayerNormCriticPolicy(MultiInputPolicy):
    """SAC's ``MultiInputPolicy`` with layer-normalised critics (the actor is SB3's)."""

    def make_critic(self, features_extractor=None) -> ContinuousCritic:
        critic = super().make_critic(features_extractor)
        kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        input_dim = kwargs["features_dim"] + get_action_dim(self.action_space)
        critic.q_networks = []
        for idx in range(critic.n_critics):
            q_net = layer_norm_mlp(input_dim, kwargs["net_arch"], kwargs["activation_fn"])
            setattr(critic, f"qf{idx}", q_net)  # replaces SB3's module of that name
            critic.q_networks.append(q_net)
        return critic.to(self.device)
