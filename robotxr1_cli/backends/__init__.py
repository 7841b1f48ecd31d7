"""Backends turn instructions into MPC parameters. This layer holds the fixed ones
(``default``, ``params:FILE``); language-model backends plug into the same registry."""

from robotxr1_cli.backends.fixed import DefaultParams, ParamsFile, resolve_model

__all__ = ["DefaultParams", "ParamsFile", "resolve_model"]
