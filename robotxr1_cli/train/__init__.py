"""Training on TRL: SFT and GRPO for both roles, the rewards, the callbacks, and the tiny pipeline.

May import: ``deploy`` (the pipeline quantizes what it trained), ``eval``, ``datagen``, ``sources``,
``llm``, ``env`` and the shared leaves.
"""
