"""A subscriber process for the end-to-end tests and benches: counts what
arrives per instrument (as a router at the endpoint, or as a client of it). Prints "ready" when subscribed; on SIGTERM prints a JSON
summary (per instrument: messages, samples, sequence gaps, sha256 of each payload)."""

from __future__ import annotations

import hashlib
import json
import signal
import sys
import threading
import time

from recordings.block_schema import decode
from twin.bus import open_session


def main() -> None:
    endpoint, rig = sys.argv[1], sys.argv[2]
    slow = float(sys.argv[3]) if len(sys.argv) > 3 else 0.0
    mode = sys.argv[4] if len(sys.argv) > 4 else "router"  # router: listen at endpoint; client: connect to it
    lock = threading.Lock()
    stats: dict[str, dict] = {}
    order: list[list] = []  # [instrument, sha256, receive time (monotonic s)] in arrival order

    def on_sample(s) -> None:  # noqa: ANN001
        key = str(s.key_expr)
        if "/solver/" in key:
            return
        data = s.payload.to_bytes()
        b = decode(data)
        with lock:
            st = stats.setdefault(b.instrument, {"messages": 0, "samples": 0, "gaps": 0, "next": 0, "sha": [],
                                                 "key": key})
            if b.sequence != st["next"]:
                st["gaps"] += 1
            st["next"] = b.sequence + 1
            st["messages"] += 1
            st["samples"] += b.values.shape[0]
            st["sha"].append(hashlib.sha256(data).hexdigest())
            order.append([b.instrument, st["sha"][-1], time.monotonic()])
        if slow:
            threading.Event().wait(slow)

    if mode == "router":
        session = open_session("router", listen=[endpoint])
    else:
        for _ in range(600):  # the hub may not be up yet: a client fails at once, so retry
            try:
                session = open_session("client", connect=[endpoint])
                break
            except Exception:  # noqa: BLE001
                time.sleep(0.1)
        else:
            raise SystemExit(f"no router at {endpoint}")
    sub = session.declare_subscriber(f"vtrack/{rig}/**", on_sample)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    print("ready", flush=True)
    done.wait()
    sub.undeclare()
    with lock:
        stats["_order"] = order
        print(json.dumps(stats), flush=True)
    session.close()


if __name__ == "__main__":
    main()
