"""The language model in the loop: prompts, retrieval, backends, parsing, and the two roles.

``prompts`` and ``rag`` build what the model reads; ``backends/`` turn chat
messages into text (Hugging Face, llama.cpp GGUF, OpenAI-compatible HTTP, a
scripted fake); ``parsing`` and ``grammar`` turn text into bounded
parameters or a True/False answer; ``roles`` ties them together
(``MPCTuner``, ``DecisionJudge``); ``tiny`` builds the project's own model.

May import: ``env.behaviours`` (the prompt sets, no numpy or CasADi), the
shared leaves, and numpy. Never casadi or the rest of ``env``: nothing here
drives the car.
"""
