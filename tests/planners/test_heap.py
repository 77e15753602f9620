"""The shared lazy min-heap (``planners.heap``): pops in key order, grows from any capacity,
for the dtypes its two users give it (float/int64 in visibility_grid, int64/int32 in MAPF)."""

from __future__ import annotations

import numpy as np
import pytest

from planners.heap import heap_pop, heap_push


@pytest.mark.parametrize(
    ("key_dtype", "node_dtype"), [(np.float64, np.int64), (np.int64, np.int32)]
)
@pytest.mark.parametrize("capacity", [0, 1, 7])
def test_pops_in_key_order_and_grows(key_dtype: type, node_dtype: type, capacity: int) -> None:
    rng = np.random.default_rng(capacity)
    keys = rng.integers(0, 50, 300).astype(key_dtype)  # duplicates included
    heap_key, heap_node = np.empty(capacity, key_dtype), np.empty(capacity, node_dtype)
    size = 0
    for node, key in enumerate(keys):
        heap_key, heap_node = heap_push(heap_key, heap_node, size, key, node_dtype(node))
        size += 1
    popped = []
    while size > 0:
        popped.append(int(heap_node[0]))
        size = heap_pop(heap_key, heap_node, size)
    assert sorted(popped) == list(range(len(keys)))
    assert [keys[n] for n in popped] == sorted(keys)
