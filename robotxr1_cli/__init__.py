"""rxr: closed-loop RL for small language models that tune a robot car's MPC."""

__version__ = "0.1.0"
