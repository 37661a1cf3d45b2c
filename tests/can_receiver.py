"""A DAQ-side receiver for the CAN emulation tests: opens a python-can bus, prints
"ready", decodes every frame with the given DBC until the bus has been quiet for a
second after the first frame, then prints JSON per message: counters, status values and
the decoded samples (n x 3)."""

from __future__ import annotations

import json
import sys
import time

import can
import cantools


def main() -> None:
    dbc, interface, channel, fd = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4] == "fd"
    db = cantools.database.load_file(dbc)
    kw = {"interface": interface, "channel": channel}
    if interface == "udp_multicast":
        kw.update(fd=fd, hop_limit=1)
    bus = can.Bus(**kw)
    if interface == "udp_multicast":
        # a DAQ host's receive buffer, not the 200 KB default: a busy 2-core machine
        # (the test suite beside it) must not make the kernel drop datagrams
        import socket

        sock = bus._multicast._socket
        try:
            sock.setsockopt(socket.SOL_SOCKET, getattr(socket, "SO_RCVBUFFORCE", 33), 16 << 20)
        except OSError:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 16 << 20)
    print("ready", flush=True)
    out: dict[str, dict] = {}
    unknown = 0
    errors = 0
    first = None
    deadline = time.monotonic() + 400  # a live twin in a fresh session first builds its modal basis
    raw = []  # received as fast as possible, decoded after the bus went quiet
    while time.monotonic() < deadline:
        m = bus.recv(timeout=1.0)
        if m is None:
            if first is not None:
                break
            continue
        first = first or time.monotonic()
        raw.append((time.monotonic(), m))
    for t, m in raw:
        if m.is_error_frame:
            errors += 1
            continue
        try:
            msg = db.get_message_by_frame_id(m.arbitration_id)
        except KeyError:
            unknown += 1
            continue
        d = msg.decode(bytes(m.data), scaling=True)
        o = out.setdefault(msg.name, {"counter": [], "status": [], "samples": [], "t": []})
        o["t"].append(t)
        o["counter"].append(int(d["COUNTER"]))
        o["status"].append(int(d["STATUS"]))
        k = 0
        while f"X{k}" in d:
            o["samples"].append([float(d[f"{a}{k}"]) for a in "XYZ"])
            k += 1
    bus.shutdown()
    print(json.dumps({"messages": out, "unknown": unknown, "error_frames": errors}), flush=True)


if __name__ == "__main__":
    main()
