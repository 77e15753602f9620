"""Executor backends: where planning runs (``local`` = a process pool on this machine)."""
