"""Ant colonies on grids: one shared loop (``core``), one module per variant.

``classic`` is seed 002's ant algorithm (``aco``); ``hybrid`` is seed 004's improved hybrid
(``aco_hybrid``). ``lattice`` turns grids into colony graphs and runs back into results.
"""
