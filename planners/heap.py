"""The binary min-heap of the compiled best-first searches that push duplicates instead of
decreasing keys (a stale entry is skipped when popped): two parallel arrays, keys and nodes,
of any numeric dtypes; ``heap_push`` doubles them when full. ``planners.search`` keeps its own
indexed heap, because it decreases keys in place."""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def heap_push(heap_key, heap_node, size, key, node):  # type: ignore[no-untyped-def]
    """Add (key, node) to the heap of ``size`` entries; returns the (maybe grown) arrays."""
    if size == heap_key.shape[0]:
        grown_key = np.empty(2 * size + 1, heap_key.dtype)
        grown_node = np.empty(2 * size + 1, heap_node.dtype)
        grown_key[:size] = heap_key[:size]
        grown_node[:size] = heap_node[:size]
        heap_key, heap_node = grown_key, grown_node
    i = size
    while i > 0:
        p = (i - 1) >> 1
        if heap_key[p] <= key:
            break
        heap_key[i] = heap_key[p]
        heap_node[i] = heap_node[p]
        i = p
    heap_key[i] = key
    heap_node[i] = node
    return heap_key, heap_node


@njit(cache=True)
def heap_pop(heap_key, heap_node, size):  # type: ignore[no-untyped-def]
    """Remove the root (read ``heap_node[0]`` first) from a heap of ``size`` > 0 entries;
    returns the new size."""
    size -= 1
    key, node = heap_key[size], heap_node[size]
    i = 0
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and heap_key[c + 1] < heap_key[c]:
            c += 1
        if heap_key[c] >= key:
            break
        heap_key[i] = heap_key[c]
        heap_node[i] = heap_node[c]
        i = c
    heap_key[i] = key
    heap_node[i] = node
    return size
