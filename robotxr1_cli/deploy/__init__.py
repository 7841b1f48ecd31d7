"""Deployment: GGUF conversion and quantization, the OpenAI-compatible server.

May import: ``eval``, ``datagen``, ``sources``, ``llm``, ``env`` and the shared leaves.
"""
