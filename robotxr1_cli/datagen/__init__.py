"""Data: decision windows and their labels, the oracle search, SFT sets, chat-format readers.

``labels`` (instructions and rule labels, numpy only), ``decision`` (the
eight driving styles in the simulator), ``oracle`` (CMA-ES over rollouts),
``sft`` (SFT sets and their teachers), ``chat`` (chat JSONL and ShareGPT).

May import: ``env``, ``llm``, ``sources`` and the shared leaves.
"""
