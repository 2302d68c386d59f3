"""Tiny stand-in nodes that the orchestration tests start as processes."""
