"""Protocols, runners, metrics and result tables. Nothing here imports torch."""
