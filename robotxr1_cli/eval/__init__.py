"""Evaluation: the paper's tables and the benchmarks.

``control`` (Table 2: improvement over the default MPC), ``decision``
(decision accuracy), ``drive`` (one instruction rolled out and scored),
``plots``, ``bench`` (simulator + MPC speed) and ``bench_llm`` (inference).

May import: ``env``, ``llm``, ``sources``, ``datagen`` and the shared leaves.
"""
