"""Recipes: compositions of the stages (data, training, quantization, evaluation) into one run.

A recipe sits above every stage it strings together and holds no mechanism of its own: each step is a call a
user could make through its own command. ``pipeline`` is ``rxr tiny-pipeline``; ``report`` renders its tables.
"""
