"""Evaluation: closed-loop scenarios, metrics, reports and plots."""
