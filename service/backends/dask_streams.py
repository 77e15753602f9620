"""Shorter batching intervals on a Dask cluster's streams (imports only ``distributed``: the
scheduler unpickles ``StreamIntervals`` and must not import numba for it).

``distributed`` batches the messages of each long-lived stream (``BatchedSend``) and hard-codes
the interval: a message sent within ``interval`` of the previous send waits for the rest of
it – 10 ms on the client's stream to the scheduler, 5 ms on the scheduler's to each worker, 2
ms on a worker's to the scheduler and on the scheduler's to each client. A stream that was idle
sends at once, but one task is several messages (its graph, the result's release, the next
task's graph), so one task at a time paid most of those intervals: ~11 ms per task against
~1 ms for the local pool. Under load the batching still happens (everything queued while a
send is in flight goes out together); only the idle wait shrinks.

There is no public setting for these intervals, so this sets the ``interval`` attribute of the
``BatchedSend`` objects after they exist: the client's (``Client.scheduler_comm``, set by the
backend after it connects and again after a reconnect), the scheduler's to each worker and each
client (this scheduler plugin), and each worker's (the ``WarmUp`` worker plugin).
"""

from __future__ import annotations

from typing import Any

from distributed.diagnostics.plugin import SchedulerPlugin

# Seconds; 0 would be one write per message under load; 0.5 ms still coalesces a burst.
STREAM_INTERVAL_S = 0.0005


def shorten(stream: Any, interval: float = STREAM_INTERVAL_S) -> None:
    """Set a ``BatchedSend``'s interval (no-op for anything without one)."""
    if stream is not None and hasattr(stream, "interval"):
        stream.interval = min(float(stream.interval), interval)


class StreamIntervals(SchedulerPlugin):
    """On the scheduler: shorten the streams to every worker and every client."""

    name = "planner-stream-intervals"

    def __init__(self, interval: float = STREAM_INTERVAL_S) -> None:
        self.interval = interval

    async def start(self, scheduler: Any) -> None:
        for stream in [*scheduler.stream_comms.values(), *scheduler.client_comms.values()]:
            shorten(stream, self.interval)

    def add_worker(self, scheduler: Any, worker: str) -> None:
        shorten(scheduler.stream_comms.get(worker), self.interval)

    def update_graph(self, scheduler: Any, *, client: str, **kwargs: Any) -> None:
        # a client's stream exists only after ``add_client`` ran; its first graph is the
        # earliest hook that sees it (one dict lookup per graph)
        shorten(scheduler.client_comms.get(client), self.interval)
