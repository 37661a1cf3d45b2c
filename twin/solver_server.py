"""The FE solver as a backend process: zenoh query/reply control, state blocks out.

``vtrack solver`` runs :func:`serve`. Control keys (``vtrack/<rig>/solver/...``):

- ``info``: JSON {rig, pid, software, state (idle|running), run, progress_s, model (the
  last run's model: modes kept and below the cut-off, rates, ring)}
- ``start``: payload JSON {run, config_toml, duration_s, block_samples}; replies
  {ok, error?} at once (a bad configuration is refused here, with the field named)
  and then streams the run's blocks on ``vtrack_solver/<rig>/state/<run>``
  (see :mod:`solver_bridge.state_wire`), sequence-numbered, ending with an
  ``end`` (or ``error``) message
- ``alive``: a liveliness token, present while the process lives;
- ``status``: like ``info``; ``stop``: ends the current run early; ``exit``: ends the
  process after the current block.

The state stream is published with ``CongestionControl.BLOCK``: the consumer (the
``vtrack run`` process, which records) must see every block, and its pace is the
run's pace.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from typing import Any

from solver_bridge.rolling import BLOCK_SAMPLES
from solver_bridge.state_wire import block_arrays, pack
from twin.bus import control_key, open_session, state_key


class SolverServer:
    def __init__(self, session: Any, rig: str) -> None:
        import zenoh

        self._zenoh = zenoh
        self.session = session
        self.rig = rig
        self.state = "idle"
        self.run_id: str | None = None
        self.progress_s = 0.0
        self.model: dict[str, Any] = {}  # of the last run: modes, rates, ring
        self.stop_flag = threading.Event()
        self.exit_flag = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        # kept alive by zenoh itself (no Python needed): a busy solver - one building the
        # modal basis inside LAPACK, which holds the GIL - is still seen as alive; a dead
        # one's token goes with its connection
        self._token = session.liveliness().declare_token(control_key(rig, "alive"))
        self._queryables = [
            session.declare_queryable(control_key(rig, "info"), self._on_info),
            session.declare_queryable(control_key(rig, "status"), self._on_info),
            session.declare_queryable(control_key(rig, "start"), self._on_start),
            session.declare_queryable(control_key(rig, "stop"), self._on_stop),
            session.declare_queryable(control_key(rig, "exit"), self._on_exit),
        ]

    # --- control ------------------------------------------------------------------
    def _reply(self, q: Any, doc: dict[str, Any]) -> None:
        q.reply(q.key_expr, json.dumps(doc).encode())

    def info(self) -> dict[str, Any]:
        from importlib.metadata import PackageNotFoundError, version

        try:
            sw = version("vtrack")
        except PackageNotFoundError:
            sw = "unknown"
        return {"rig": self.rig, "pid": os.getpid(), "software": f"vtrack {sw}", "state": self.state,
                "run": self.run_id, "progress_s": self.progress_s, "model": self.model}

    def _on_info(self, q: Any) -> None:
        self._reply(q, self.info())

    def _on_stop(self, q: Any) -> None:
        self.stop_flag.set()
        self._reply(q, {"ok": True})

    def _on_exit(self, q: Any) -> None:
        self.stop_flag.set()
        self.exit_flag.set()
        self._reply(q, {"ok": True})

    def _on_start(self, q: Any) -> None:
        from twin.config import ConfigError, config_from_toml

        try:
            req = json.loads(q.payload.to_bytes()) if q.payload is not None else {}
            run = str(req["run"])
            duration = float(req["duration_s"])
            block = int(req.get("block_samples", BLOCK_SAMPLES))
            cfg = config_from_toml(str(req.get("config_toml", "")), "config")
        except ConfigError as exc:
            self._reply(q, {"ok": False, "bad_input": True, "error": str(exc)})
            return
        except (KeyError, ValueError, TypeError) as exc:
            self._reply(q, {"ok": False, "bad_input": True, "error": f"start request: {exc}"})
            return
        if not 0 < duration <= 86400 or not 64 <= block <= 1 << 20:
            self._reply(q, {"ok": False, "bad_input": True, "error": "start request: duration_s or block_samples out of range"})
            return
        with self._lock:
            if self.state == "running":
                self._reply(q, {"ok": False, "error": f"busy with run {self.run_id}"})
                return
            self.state = "running"
            self.run_id = run
            self.progress_s = 0.0
            self.stop_flag.clear()
            self._thread = threading.Thread(target=self._run, args=(cfg, run, duration, block), daemon=True)
            self._thread.start()
        self._reply(q, {"ok": True, "run": run})

    # --- the run ------------------------------------------------------------------
    def _run(self, cfg: Any, run: str, duration: float, block: int) -> None:
        from twin.gap.twin_run import rolling_run

        pub = self.session.declare_publisher(state_key(self.rig, run),
                                             congestion_control=self._zenoh.CongestionControl.BLOCK)
        seq = 0
        try:
            rr = rolling_run(cfg, duration)
            self.model = {"track_modes": rr.track.n_modes, "track_modes_below_fmax": rr.track.n_modes_total,
                          "modal_fmax_hz": cfg.simulation.modal_fmax_hz, "output_rate_hz": rr.fs, "dt_s": rr.dt,
                          "circumference_m": rr.track.circumference_m, "sleepers": cfg.track.layout.n_sleepers}
            first = 0
            for b in rr.blocks(duration, block):
                n = b.t_s.size
                pub.put(pack({"seq": seq, "run": run, "first_sample": first, "fs": rr.fs, "n": n},
                             block_arrays(b, cfg.track.layout.sensor_sleeper)))
                seq += 1
                first += n
                self.progress_s = first / rr.fs
                if self.stop_flag.is_set():
                    break
            pub.put(pack({"seq": seq, "run": run, "end": True, "stopped": self.stop_flag.is_set(),
                          "samples": first, "fs": rr.fs}))
        except Exception as exc:  # the orchestrator reports it; the server stays up
            pub.put(pack({"seq": seq, "run": run, "error": f"{type(exc).__name__}: {exc}"}))
        finally:
            pub.undeclare()
            with self._lock:
                self.state = "idle"

    def close(self) -> None:
        for q in self._queryables:
            q.undeclare()
        self._token.undeclare()


def serve(rig: str, listen: list[str], connect: list[str]) -> int:
    """Run the solver until asked to exit (``exit`` query, SIGTERM or SIGINT)."""
    mode = "router" if listen else "client"  # a listening solver is a hub others can meet at
    session = open_session(mode, listen=listen, connect=connect)
    server = SolverServer(session, rig)
    stop = threading.Event()

    def _sig(_n: int, _f: Any) -> None:
        server.stop_flag.set()
        stop.set()

    signal.signal(signal.SIGTERM, _sig)
    signal.signal(signal.SIGINT, _sig)
    while not (stop.is_set() or server.exit_flag.is_set()):
        time.sleep(0.05)
    if server._thread is not None:
        server._thread.join(timeout=5.0)
    server.close()
    session.close()
    return 0
