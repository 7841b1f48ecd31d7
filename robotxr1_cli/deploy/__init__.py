"""Deployment: GGUF conversion and quantization, the OpenAI-compatible server, the chat with the car.

May import: ``eval``, ``datagen``, ``sources``, ``llm``, ``env`` and the shared leaves.
"""
