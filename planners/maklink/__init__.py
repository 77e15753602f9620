"""Ant colonies on a MAKLINK graph (seed 003): one shared loop (``core``), one module per variant.

``graph`` builds the MAKLINK network (convex workspace, free links, midpoint nodes);
``kernels`` holds the compiled ant walk and pheromone update; ``classic`` is the paper's
traditional colony (``aco_maklink_classic``), ``improved`` its improved colony (``aco_maklink``).
"""
