"""Scenes: each composes only the parts of the model it needs."""
