"""Multi-agent path finding (MAPF) on grids: the standard model of the Moving AI MAPF benchmark.

Time is discrete; at every step each agent moves to a 4-neighbour cell or waits. Two agents may
not be in one cell at one time (vertex conflict) nor swap cells between t and t + 1 (edge
conflict). ``goal_behavior`` "stay": an agent stays at its goal once there and still blocks it;
"disappear": it leaves the map on its (first) arrival. An agent's cost is the time of its last
arrival at its goal; objectives are ``sum_of_costs`` and ``makespan``.

Modules: ``instance`` (problem, result, the graph of free cells, distance tables), ``checker``
(the independent conflict checker), one module per solver (``pibt``, ``lacam``,
``prioritized``, ``cbs``), ``registry`` (the solvers with citations) and ``runner`` (the one
entry point: validate, prove reachability, solve, re-check, measure).
"""
