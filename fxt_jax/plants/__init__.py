"""Strict-feedback plants: the Plant type and its checks, the built-in library, the registry."""
