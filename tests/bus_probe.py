"""A subscriber process for the end-to-end tests and benches: counts what arrives per
instrument (as a router at the endpoint, or as a client of it). Prints "ready" when
subscribed; on SIGTERM prints a JSON summary (per instrument: messages, samples,
sequence gaps, sha256 of each payload; ``_order``: [instrument, sha256, receive time]
in arrival order). The callback only stamps and keeps the payload (decoding happens at
the end), so receive times are not delayed by the probe's own work - unless ``slow``
asks for a deliberately slow subscriber."""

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
    got: list[tuple[float, str, bytes]] = []

    def on_sample(s) -> None:  # noqa: ANN001
        t = time.monotonic()
        key = str(s.key_expr)
        if "/solver/" in key:
            return
        got.append((t, key, s.payload.to_bytes()))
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
    stats: dict = {}
    order = []
    for t, key, data in list(got):
        b = decode(data)
        st = stats.setdefault(b.instrument, {"messages": 0, "samples": 0, "gaps": 0, "next": 0, "sha": [], "key": key})
        if b.sequence != st["next"]:
            st["gaps"] += 1
        st["next"] = b.sequence + 1
        st["messages"] += 1
        st["samples"] += b.values.shape[0]
        st["sha"].append(hashlib.sha256(data).hexdigest())
        order.append([b.instrument, st["sha"][-1], t])
    stats["_order"] = order
    print(json.dumps(stats), flush=True)
    session.close()


if __name__ == "__main__":
    main()
