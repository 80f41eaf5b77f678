"""RL agents on NaoReach with stable-baselines3: training, behaviour cloning, agent files.

``from agents import load_agent`` loads a shipped or trained agent as a policy with SB3's ``predict``.
"""

from .artifacts import LoadedAgent, export_agent, load_agent

__all__ = ["LoadedAgent", "export_agent", "load_agent"]
