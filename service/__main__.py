"""``python -m service``: one uvicorn process serving ``create_app`` (PLANNER_HOST:PLANNER_PORT)."""

from __future__ import annotations

import gc
import signal
from types import FrameType

import uvicorn

from service import logs
from service.app import create_app
from service.connections import BACKLOG, connection_cap, protocol_class
from service.settings import Settings


def _exit_after_graceful_shutdown(signum: int, frame: FrameType | None) -> None:
    """uvicorn re-raises the signal that stopped it once it has shut down gracefully; exit
    normally then, so that atexit handlers (multiprocessing's clean-up) still run."""
    raise SystemExit(0)


def main() -> None:
    settings = Settings()
    logs.configure(settings.log_level, settings.log_format)
    signal.signal(signal.SIGTERM, _exit_after_graceful_shutdown)
    app = create_app(settings)
    cap = connection_cap(settings.max_connections, settings.workers)
    # Everything imported and built so far lives as long as the process: keep it out of the
    # cyclic GC's full collections (each walked ~116k objects, a ~60 ms pause under load).
    gc.collect()
    gc.freeze()
    try:
        uvicorn.run(
            app,
            host=settings.host,
            port=settings.port,
            log_level=settings.log_level,
            log_config=None,  # service.logs configured the handlers (text or JSON)
            access_log=False,  # service.edge writes one line per request, with its latency
            timeout_graceful_shutdown=10,
            timeout_keep_alive=settings.keep_alive_s,
            http=protocol_class(settings.header_timeout_s, cap),
            backlog=BACKLOG,
        )
    except KeyboardInterrupt:  # Ctrl+C, re-raised by uvicorn after its graceful shutdown
        pass


if __name__ == "__main__":
    main()
