"""Deployment: GGUF conversion and quantization, the OpenAI-compatible server, the chat with the car.

- ``quantize``: merge, convert to GGUF, quantize, check against the HF model;
- ``serve``: the OpenAI-compatible server;
- deploy-chat without a UI: ``answerers`` (model or table -> Answer), ``session`` (the car driving, answers
  in the background, the decision loop, the event log), ``commands`` (a line of input, a script).

May import: ``train``, ``eval``, ``datagen``, ``sources``, ``llm``, ``env`` and the shared leaves.
"""
