"""Training on TRL: SFT and GRPO for both roles, the rewards and the callbacks.

May import: ``eval``, ``datagen``, ``sources``, ``llm``, ``env`` and the shared leaves.
"""
