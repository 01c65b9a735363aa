"""Orchestration: jobs that chain recording, datasets, training, export and evaluation.

Each module runs one job end to end and writes its report; the stages themselves live in
``data``, ``learn`` and ``eval``.
"""
