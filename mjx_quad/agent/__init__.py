"""TD3 agent: networks, losses and updates, exploration noise."""
from mjx_quad.agent import networks, noise, td3
from mjx_quad.agent.networks import Actor, Critic, TwinCritic
from mjx_quad.agent.td3 import Networks, TD3State

__all__ = ["networks", "noise", "td3", "Actor", "Critic", "TwinCritic", "Networks", "TD3State"]
