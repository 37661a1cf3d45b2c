"""The ``vtrack`` command line: thin shells over the solver's pure functions.

Exit codes: 0 success, 2 bad input (one line on stderr naming the field or file),
1 anything else; 130 interrupted (Ctrl-C), 141 the reader of stdout closed it
(``| head``). ``--json`` prints one JSON document on stdout and nothing else there;
progress and logs go to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from twin.config import ConfigError, RigConfig, dump_config, load_config

EXIT_OK, EXIT_FAIL, EXIT_BAD_INPUT = 0, 1, 2
EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 130, 141  # 128 + SIGINT, 128 + SIGPIPE, as a shell reports them

CONFIG_HELP = ("rig TOML file, or a preset: calibrated (the default), published (the study's rig) or flexible-web "
               "(the rail's web flexible, refitted)")


class BadInput(Exception):
    """User input the command cannot use; the message is the one line printed."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse's own errors: one line, exit 2
        self.exit(EXIT_BAD_INPUT, f"vtrack: error: {message}\n")


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _model(cfg: RigConfig):  # type: ignore[no-untyped-def]
    from solver_bridge.track_model import assemble

    return assemble(cfg.track)


def _check_band(cfg: RigConfig, fmin: float, fmax: float) -> None:
    limit = cfg.track.mesh.max_frequency_hz
    if not fmin > 0:
        raise BadInput(f"--fmin must be > 0 Hz, got {fmin:g}")
    if fmax > limit:
        raise BadInput(f"--fmax {fmax:g} Hz is above the model's validity ({limit:g} Hz, track.mesh.max_frequency_hz)")
    if fmin >= fmax:
        raise BadInput(f"--fmin ({fmin:g} Hz) must be below --fmax ({fmax:g} Hz)")


def cmd_hammer(args: argparse.Namespace) -> int:
    from solver_bridge.frf import hammer

    cfg = load_config(args.config)
    n_sl = cfg.track.layout.n_sleepers
    sleeper = cfg.track.layout.sensor_sleeper if args.sleeper is None else args.sleeper
    if not 1 <= sleeper <= n_sl:
        raise BadInput(f"--sleeper must be in 1..{n_sl}, got {sleeper}")
    _check_band(cfg, args.fmin, args.fmax)
    if not 10 <= args.points <= 100000:
        raise BadInput(f"--points must be in 10..100000, got {args.points}")
    t0 = time.perf_counter()
    model = _model(cfg)
    res = hammer(model, args.direction, sleeper, args.fmin, args.fmax, args.points)
    _log(f"hammer {args.direction} at sleeper {sleeper}: {args.points} frequencies, {model.ndof} DOF, {time.perf_counter() - t0:.1f} s")
    if args.plot:
        _plot_frf(res, Path(args.plot))
    if args.json:
        print(json.dumps(res.as_dict()))
    else:
        print(f"{'f [Hz]':>9}  {'|A| [m/s2/N]':>12}  mode")
        for p in res.peaks:
            print(f"{p.f_hz:9.1f}  {p.mag:12.4g}  {p.mode}")
    return EXIT_OK


def _plot_frf(res: Any, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(9, 6), gridspec_kw={"height_ratios": [3, 1]})
    a1.loglog(res.frequencies_hz, np.abs(res.accelerance), lw=1.0)
    for p in res.peaks:
        a1.plot(p.f_hz, p.mag, "v", color="C3", ms=4)
    a1.set_ylabel("accelerance [(m/s$^2$)/N]")
    a1.set_title(f"V-Track twin: {res.direction} hammer at sleeper {res.sleeper}")
    a1.grid(True, which="both", alpha=0.3)
    a2.semilogx(res.frequencies_hz, np.angle(res.accelerance), lw=0.8)
    a2.set_ylabel("phase [rad]")
    a2.set_xlabel("frequency [Hz]")
    a2.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=120)
    except OSError as exc:
        raise BadInput(f"{path}: cannot write plot ({exc.strerror})") from None
    finally:
        plt.close(fig)


def cmd_modes(args: argparse.Namespace) -> int:
    from solver_bridge.modes import cache_dir, config_hash, track_modes

    cfg = load_config(args.config)
    _check_band(cfg, 1.0, args.fmax)
    t0 = time.perf_counter()
    cached = (cache_dir() / f"modes-{config_hash(cfg.track)}-{args.fmax:.0f}.json").exists() and not args.no_cache
    if not cached:
        _log(f"modes: solving the track's eigenproblem to {args.fmax:g} Hz (about half a minute at 10 kHz; cached in "
             f"{cache_dir()} for the next time)")
    table = track_modes(_model(cfg), args.fmax, use_cache=not args.no_cache)
    _log(f"{len(table.frequencies_hz)} modes up to {args.fmax:g} Hz in {time.perf_counter() - t0:.1f} s")
    if args.json:
        # one document, a mode per line; frequencies to 1 mHz, energy shares to 1e-5
        rows = [json.dumps(_rounded(r)) for r in table.as_rows()]
        print('{"fmax_hz": ' + json.dumps(args.fmax) + ', "modes": [\n' + ",\n".join(rows) + "\n]}")
    else:
        print(f"{'#':>5} {'f [Hz]':>9} dir  {'pads':>5} {'fast':>5} {'slpr':>5} {'rail':>5}  mode")
        for i, row in enumerate(table.as_rows()):
            s = row["strain_energy_shares"]
            fast = s["fastening_clipped"] + s["fastening_unclipped"]
            print(
                f"{i + 1:5d} {row['f_hz']:9.1f}  {row['direction']}  {s['pad']:5.2f} {fast:5.2f} {s['sleeper']:5.2f} "
                f"{s['rail'] + s['joint']:5.2f}  {row['mode']}"
            )
    return EXIT_OK


def _rounded(row: dict[str, Any]) -> dict[str, Any]:
    """A mode-table row with its floats to the digits that mean something."""
    out: dict[str, Any] = {}
    for k, v in row.items():
        if isinstance(v, dict):
            out[k] = {p: round(float(x), 5) for p, x in v.items()}
        elif isinstance(v, float):
            out[k] = round(v, 3) if k == "f_hz" else float(f"{v:.6g}")
        else:
            out[k] = v
    return out


def cmd_calibrate(args: argparse.Namespace) -> int:
    from solver_bridge.calibration import TargetError, calibrate, load_targets

    cfg = load_config(args.config)
    out = Path(args.out)
    if out.exists() and out.is_dir():
        raise BadInput(f"{out}: is a directory, expected a .toml file path")
    if args.direction == "all":
        return _calibrate_joint(args, cfg, out)
    try:
        targets = load_targets(args.target, args.direction)
    except TargetError as exc:
        raise BadInput(str(exc)) from None
    _log(f"calibrating {len(targets.peaks)} {args.direction} peaks from {args.target}")
    res = calibrate(
        cfg.track, targets, max_evaluations=args.max_evals, global_samples=args.global_samples, seed=args.seed,
        progress=lambda n, rms: _log(f"  evaluation {n}: rms frequency error {100 * rms:.2f}%"),
    )
    from dataclasses import replace

    new_cfg = replace(cfg, track=res.params)
    summary = res.as_dict()
    header = "# vtrack calibrate --target {} --direction {}\n# fitted: {}\n# peak errors [%]: {}\n".format(
        args.target, args.direction,
        ", ".join(f"{k} = {v:.6g}" for k, v in res.fitted.items()),
        ", ".join(f"{r['name']} {r['error_pct']:+.2f}" for r in res.rows() if r["error_pct"] is not None),
    )
    try:
        out.write_text(header + dump_config(new_cfg))
    except OSError as exc:
        raise BadInput(f"{out}: cannot write ({exc.strerror})") from None
    if args.json:
        print(json.dumps(summary))
    else:
        for k, v in res.fitted.items():
            print(f"{k:40s} {res.initial[k]:12.5g} -> {v:12.5g}")
        for r in res.rows():
            mh = f"{r['model_hz']:8.1f}" if r["model_hz"] else "     n/a"
            ep = f"{r['error_pct']:+6.2f}%" if r["error_pct"] is not None else "    n/a"
            print(f"{r['name']:5s} {r['target_hz']:8.1f} {mh} {ep}  {'ok ' if r['kind_matches'] else 'MISMATCH'}  {r['model_mode']}")
        print(f"max |error| {summary['max_abs_error_pct']:.2f}%  mean |error| {summary['mean_abs_error_pct']:.2f}%  -> {out}")
    return EXIT_OK


def _calibrate_joint(args: argparse.Namespace, cfg: RigConfig, out: Path) -> int:
    from solver_bridge.calibration import TargetError
    from solver_bridge.joint_calibration import load_rig_targets
    from twin.calibrate import calibrate_rig

    try:
        targets = load_rig_targets(args.target)
    except TargetError as exc:
        raise BadInput(str(exc)) from None
    _log(f"joint calibration: hammer peaks x, y, z and the P2 band from {args.target} "
         f"(about 20-40 s per model evaluation, {args.max_evals} evaluations and a Jacobian for the uncertainties)")
    _new, summary, text = calibrate_rig(
        cfg, targets, args.max_evals, args.global_samples, args.seed,
        progress=lambda n, rms: _log(f"  evaluation {n}/{args.max_evals}: rms residual {100 * rms:.2f} %"),
    )
    try:
        out.write_text(text)
    except OSError as exc:
        raise BadInput(f"{out}: cannot write ({exc.strerror})") from None
    if args.json:
        print(json.dumps(summary))
    else:
        print(text.split("\n\n", 1)[0])
        print(f"-> {out}")
    return EXIT_OK


def cmd_simulate(args: argparse.Namespace) -> int:
    import dataclasses

    import numpy as np

    from solver_bridge.rolling import simulate
    from solver_bridge.roughness import RoughnessError
    from solver_bridge.schema import ParameterError, validate
    from twin.setup_note import setup_message

    cfg = load_config(args.config)
    if not args.duration > 0 or args.duration > 3600:
        raise BadInput(f"--duration must be in (0, 3600] s, got {args.duration:g}")
    if args.fs is not None:
        sim = dataclasses.replace(cfg.simulation, output_rate_hz=float(args.fs))
        try:
            validate(sim, "simulation.")
        except ParameterError as exc:
            raise BadInput(f"--fs: {exc.reason}") from None
        cfg = dataclasses.replace(cfg, simulation=sim)
    out = Path(args.out)
    if out.suffix != ".npz":
        raise BadInput(f"{out}: --out must end in .npz")
    if not out.parent.is_dir():
        raise BadInput(f"{out}: directory {out.parent} does not exist")
    last = [0.0]
    run_factory = None
    if cfg.effects:
        from twin.gap.twin_run import rolling_run

        def run_factory():
            return rolling_run(cfg, args.duration)
    # said once the set-up is under way (a second in): bad input found at its start
    # (a roughness file, a preload of 0) stays the one line it is
    import threading

    note = threading.Timer(1.0, _log, [f"simulate: set-up: {setup_message(cfg)}"])
    note.daemon = True
    note.start()

    def progress(done: int, total: int) -> None:
        note.cancel()
        now = time.perf_counter()
        if now - last[0] > 2.0 or done == total:
            last[0] = now
            _log(f"simulate: {done / cfg.simulation.output_rate_hz:.2f} / {total / cfg.simulation.output_rate_hz:.2f} s")

    try:
        res = simulate(cfg.rolling_inputs(), args.duration, progress=progress, run_factory=run_factory)
    except ParameterError as exc:
        raise BadInput(f"{exc.field}: {exc.reason}") from None
    except RoughnessError as exc:
        raise BadInput(str(exc)) from None
    finally:
        note.cancel()
    tmp = out.with_name(out.name + ".part.npz")
    np.savez(tmp, **res.arrays)
    tmp.replace(out)
    s = res.summary
    _log(f"simulate: {s['duration_s']:.3f} s simulated in {s['wall_s']:.2f} s of stepping (real-time factor "
         f"{s['real_time_factor']:.2f}, set-up of {s['setup_s']:.1f} s before it not counted) -> {out}")
    if s["contact_unconverged_solves"]:
        _log(f"simulate: warning: {s['contact_unconverged_solves']} contact solves stopped at the iteration cap "
             "without meeting the tolerance; the contact forces there are not converged")
    if args.json:
        print(json.dumps(s))
    else:
        for w in s["wheels"]:  # type: ignore[union-attr]
            mf = w["mean_force_n"]
            print(f"wheel {w['wheel']}: mean Fx {mf['x']:.1f} N, Fy {mf['y']:.1f} N, Fz {mf['z']:.1f} N; contact lost in {w['contact_loss_samples']} samples")
    return EXIT_OK


def cmd_instruments(args: argparse.Namespace) -> int:
    import dataclasses

    import numpy as np

    from sensors.sensor_set import SensorFileError, default_sensor_set, load_sensor_set
    from solver_bridge.schema import ParameterError, validate

    cfg = load_config(args.config)
    try:
        sset = (load_sensor_set(args.sensors, cfg.track.layout.n_sleepers) if args.sensors
                else dataclasses.replace(default_sensor_set(), daq=cfg.daq))
    except SensorFileError as exc:
        raise BadInput(str(exc)) from None
    out = Path(args.out)
    if out.suffix != ".npz":
        raise BadInput(f"{out}: --out must end in .npz")
    if not out.parent.is_dir():
        raise BadInput(f"{out}: directory {out.parent} does not exist")
    sim = Path(args.sim)
    try:
        with np.load(sim) as z:
            sig = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise BadInput(f"{sim}: cannot read simulation output ({exc})") from None
    need = ["fs", "w1_contact_force", "w1_wheel_centre_accel", "w1_axlebox_accel"]
    missing = [k for k in need if k not in sig]
    if missing:
        raise BadInput(f"{sim}: missing array {missing[0]!r} (not a `vtrack simulate` output)")
    for k, v in sig.items():
        if v.dtype.kind == "f" and not np.all(np.isfinite(v)):
            raise BadInput(f"{sim}: array {k!r} holds NaN or infinite values")
    if args.daq_rate is not None:
        sset = dataclasses.replace(sset, daq=dataclasses.replace(sset.daq, sample_rate_hz=float(args.daq_rate)))
    t0 = time.perf_counter()
    try:
        validate(sset.daq, "daq.")
        cfg = dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation, output_rate_hz=float(sig["fs"])))
        ins = cfg.instruments(sset, compensation=True if args.compensation else None)
        blocks = ins.process(sig)
    except ParameterError as exc:  # the filter's fields are the config's, the DAQ's the sensor list's
        where = (args.config or "config") if exc.field.startswith("dynamometer.") else (args.sensors or "sensors")
        raise BadInput(f"{where}: {exc.field}: {exc.reason}") from None
    wall = time.perf_counter() - t0
    arrays: dict[str, Any] = {"fs_daq": np.array(ins.rate)}
    summary: dict[str, Any] = {"daq_rate_hz": ins.rate, "wall_s": wall, "instruments": []}
    for b in blocks:
        key = b.instrument.replace("/", "_")
        arrays[key] = b.values
        arrays[key + "_clipped"] = b.clipped
        arrays[key + "_channels"] = np.array(b.channels)
        summary["instruments"].append({"instrument": b.instrument, "channels": list(b.channels), "units": list(b.units),
                                       "samples": int(b.values.shape[0]), "clipped_samples": int(b.clipped.sum())})
    tmp = out.with_name(out.name + ".part.npz")
    np.savez(tmp, **arrays)
    tmp.replace(out)
    duration = len(sig["t"]) / float(sig["fs"]) if "t" in sig else 0.0
    summary["real_time_factor"] = duration / wall if wall > 0 else None
    if args.json:
        print(json.dumps(summary))
    else:
        for r in summary["instruments"]:
            print(f"{r['instrument']:32s} {', '.join(r['channels'])}: {r['samples']} samples, {r['clipped_samples']} clipped")
    return EXIT_OK


def cmd_solver(args: argparse.Namespace) -> int:
    from twin.solver_server import serve

    if not args.listen and not args.connect:
        args.connect = ["tcp/127.0.0.1:7447"]
    return serve(args.rig, args.listen or [], args.connect or [])


def cmd_run(args: argparse.Namespace) -> int:
    from twin.live import RunFailed, RunOptions, run_live

    cfg = load_config(args.config)
    if not 0 < args.duration <= 86400:
        raise BadInput(f"--duration must be in (0, 86400] s, got {args.duration:g}")
    record = None
    if args.record:
        record = Path(args.record)
        if record.suffix != ".mcap":
            raise BadInput(f"{record}: --record must end in .mcap")
        if record.exists():
            raise BadInput(f"{record}: exists (vtrack does not overwrite a recording)")
        if not record.parent.is_dir():
            raise BadInput(f"{record}: directory {record.parent} does not exist")
    opt = RunOptions(duration_s=args.duration, realtime=args.realtime, record=record, rig=args.rig or cfg.rig_name,
                     run=args.run, listen=args.listen or [], connect=args.connect or [],
                     compensation=True if args.compensation else None, progress=not args.json)
    try:
        summary = run_live(cfg, opt)
    except RunFailed as exc:
        print(f"vtrack run: {exc}" + (f" (recording {record} holds everything up to there)" if record else ""),
              file=sys.stderr)
        return EXIT_FAIL
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    except KeyboardInterrupt:
        print("vtrack run: interrupted" + (f"; {record} finished" if record else ""), file=sys.stderr)
        return 130
    if args.json:
        print(json.dumps(summary))
    else:
        srtf = summary.get("streaming_real_time_factor")
        print(f"run {summary['run']}: {summary['duration_s']:.2f} s simulated in {summary['wall_s']:.2f} s wall "
              f"({summary['setup_s']:.1f} s solver set-up, then streaming at "
              + (f"{srtf:.2f}x real time" if srtf else "n/a") + f"), {len(summary['instruments'])} instruments on "
              f"vtrack/{summary['rig']}/{summary['run']}/..."
              + (f", recorded to {record}" if record else "; nothing recorded (give --record F.mcap to keep it)"))
    return EXIT_OK


def cmd_recover(args: argparse.Namespace) -> int:
    from recordings.mcap_file import RecordingError, recover

    src = Path(args.file)
    out = Path(args.out) if args.out else src.with_name(src.stem + ".recovered.mcap")
    if out.exists():
        raise BadInput(f"{out}: exists (vtrack does not overwrite a recording)")
    if not out.parent.is_dir():
        raise BadInput(f"{out}: directory {out.parent} does not exist")
    try:
        n, needed = recover(src, out)
    except RecordingError as exc:
        raise BadInput(str(exc)) from None
    print(f"{src}: {'recovered' if needed else 'intact;'} {n} messages written to {out}")
    return EXIT_OK


def cmd_monitor(args: argparse.Namespace) -> int:
    from twin.monitor import run_monitor

    if args.rrd:
        rrd = Path(args.rrd)
        if rrd.suffix != ".rrd":
            raise BadInput(f"{rrd}: --rrd must end in .rrd")
        if not rrd.parent.is_dir():
            raise BadInput(f"{rrd}: directory {rrd.parent} does not exist")
    if not args.rrd and not args.spawn:
        raise BadInput("give --rrd F.rrd (headless) or --spawn (open the rerun viewer)")
    try:
        stats = run_monitor(args.rig, args.connect or [], args.rrd, args.spawn, args.seconds, args.idle_exit,
                            hub_wait_s=args.wait, log=_log)
    except ConnectionError as exc:
        raise BadInput(str(exc)) from None
    if not stats.blocks:
        _log(f"monitor: the hub was there but no instrument of rig {args.rig!r} published (is `vtrack run` running, "
             "with that --rig?)")
    if args.json:
        print(json.dumps(stats.as_dict()))
    else:
        print(f"monitor: {sum(stats.blocks.values())} blocks from {len(stats.blocks)} instruments, "
              f"{sum(stats.gaps.values())} gaps, {stats.spectra} spectra" + (f"; wrote {args.rrd}" if args.rrd else ""))
    return EXIT_OK


def cmd_replay(args: argparse.Namespace) -> int:
    from recordings.mcap_file import RecordingError
    from twin.replay import replay

    try:
        summary = replay(Path(args.file), args.speed, args.loop, args.rig, args.run, args.listen, args.connect,
                         progress=not args.json, lossless=args.lossless, latency_qos=args.latency_qos)
    except (RecordingError, ValueError) as exc:
        raise BadInput(str(exc)) from None
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"replayed {summary['messages']} messages ({summary['span_s']:.2f} s at x{summary['speed']:g}) on "
              f"vtrack/{summary['rig']}/{summary['run']}/...")
    return EXIT_OK


_READERS = {".csv": "csv", ".txt": "csv", ".tdms": "tdms", ".mf4": "mdf", ".mdf": "mdf", ".blf": "can", ".asc": "can"}


def cmd_import(args: argparse.Namespace) -> int:
    import dataclasses

    from recordings.can_format import load_dbc, read_can_log
    from recordings.channel_map import MapError, load_map
    from recordings.csv_format import read_csv
    from recordings.mdf_format import read_mdf
    from recordings.measured import ImportError_, write_recording
    from recordings.tdms_format import read_tdms
    from twin.config import OperatingCondition

    src = Path(args.src)
    out = Path(args.out)
    if src.is_dir():
        raise BadInput(f"{src}: is a directory, expected a DAQ export file (CSV, TDMS, MF4 or a CAN log)")
    if out.suffix != ".mcap":
        raise BadInput(f"{out}: --out must end in .mcap")
    if out.exists():
        raise BadInput(f"{out}: exists (vtrack does not overwrite a recording)")
    if not out.parent.is_dir():
        raise BadInput(f"{out}: directory {out.parent} does not exist")
    fmt = args.format or _READERS.get(src.suffix.lower())
    if fmt is None and src.suffix.lower() == ".mcap":
        raise BadInput(f"{src}: already a rig recording (MCAP): use it as it is (`vtrack compare`, `gap`, `replay`), "
                       "or `vtrack export` it")
    if fmt is None:
        raise BadInput(f"{src}: unknown export format {src.suffix!r} (give --format csv|tdms|mdf|can)")
    if not src.exists():
        raise BadInput(f"{src}: no such file")
    known = {f.name for f in dataclasses.fields(OperatingCondition)}
    cond = {}
    for kv in args.condition or []:
        k, _, v = kv.partition("=")
        if k not in known:
            raise BadInput(f"--condition {k}: unknown (known: {', '.join(sorted(known))})")
        try:
            cond[k] = float(v)
        except ValueError:
            raise BadInput(f"--condition {k}: not a number: {v!r}") from None
    try:
        cmap = load_map(args.map)
        if fmt == "can":
            sig = read_can_log(src, args.rate, load_dbc(args.dbc))
        else:
            sig = {"csv": read_csv, "tdms": read_tdms, "mdf": read_mdf}[fmt](src, args.rate)
        res = write_recording(sig, cmap, out, str(src), rig=args.rig, run=args.run or src.stem, condition=cond)
    except (ImportError_, MapError) as exc:
        raise BadInput(str(exc)) from None
    counts = res.counts
    summary = {"source": str(src), "format": fmt, "out": str(out), "rate_hz": sig.rate_hz, "instruments": counts,
               "kept": res.kept, "skipped": res.skipped, "condition": {**cond, **cmap.condition}}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{src} -> {out}: " + ", ".join(f"{k} ({v} samples)" for k, v in counts.items()))
        renamed = [f"{s} as {n}" for s, n in res.kept.items() if s != n]
        print(f"kept {len(res.kept)} channels" + (f" ({', '.join(renamed)})" if renamed else ""))
        if res.skipped:
            print(f"skipped {len(res.skipped)} channel{'s' if len(res.skipped) > 1 else ''}, neither rig names nor in "
                  f"the map: {', '.join(res.skipped)}")
        if not summary["condition"]:
            print("no operating condition recorded: `vtrack gap` needs it (--condition preload_n=4500 ... or a "
                  "[condition] table in the map)")
    return EXIT_OK


def cmd_export(args: argparse.Namespace) -> int:
    from recordings.can_format import write_can_log
    from recordings.csv_format import write_csv
    from recordings.mcap_file import RecordingError
    from recordings.mdf_format import write_mdf
    from recordings.measured import signals_of_recording
    from recordings.tdms_format import write_tdms

    out = Path(args.out)
    fmt = _READERS.get(out.suffix.lower())
    if fmt is None:
        raise BadInput(f"{out}: --out must end in .csv, .tdms, .mf4, .blf or .asc")
    if out.exists():
        raise BadInput(f"{out}: exists (vtrack does not overwrite an export)")
    try:
        sig = signals_of_recording(args.file)
    except (RecordingError, ValueError) as exc:
        raise BadInput(str(exc)) from None
    if sig.dropped_samples:
        _log(f"export: the instruments of {args.file} end unevenly (a recovered recording?): cut to the "
             f"{sig.n / sig.rate_hz:.3f} s they all cover (" + ", ".join(
                 f"{k} -{v}" for k, v in sig.dropped_samples.items()) + " samples)")
    try:
        {"csv": write_csv, "tdms": write_tdms, "mdf": write_mdf, "can": write_can_log}[fmt](sig, out)
    except OSError as exc:
        raise BadInput(f"{out}: cannot write ({exc.strerror or exc})") from None
    print(f"{args.file} -> {out}: {len(sig.channels)} channels, {sig.n} samples at {sig.rate_hz:g} Hz")
    return EXIT_OK


def cmd_compare(args: argparse.Namespace) -> int:
    from recordings.compare import compare
    from recordings.mcap_file import RecordingError
    from twin.config import spans_from_toml

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise BadInput(f"{out}: exists and is not a directory")
    try:
        summary = compare(args.a, args.b, out, args.window, spans_of=spans_from_toml)
    except RecordingError as exc:
        raise BadInput(str(exc)) from None
    if not any("axes" in e for e in summary["instruments"].values()):
        raise BadInput(f"{args.a}, {args.b}: no instrument in common to compare")
    if args.json:
        print(json.dumps(summary))
    else:
        for inst, e in summary["instruments"].items():
            for ch, ax in e.get("axes", {}).items():
                big = ax["largest_band_diff"]
                print(f"{inst:24s} {ch:12s} largest band difference {big['diff_db']:+.1f} dB at {big['f_nominal_hz']:g} Hz "
                      f"[{big['ci95_lo_db']:+.1f}, {big['ci95_hi_db']:+.1f}]")
        print(f"report: {out / 'index.html'}")
    return EXIT_OK


def _source_rate(src: Path) -> float:
    """The DAQ rate of a recording's instruments (one line naming the file if it is none)."""
    from recordings.mcap_file import Recording, RecordingError

    try:
        with Recording(src) as rec:
            rates = {i.rate_hz for n, i in rec.instruments.items() if not n.endswith("/position")}
    except RecordingError as exc:
        raise BadInput(str(exc)) from None
    if not rates:
        raise BadInput(f"{src}: no instrument to emulate (not a rig recording?)")
    return max(rates)


def cmd_can(args: argparse.Namespace) -> int:
    from sensors.can_bus_load import plan, refusal
    from sensors.can_emulator import Faults, can_sensors, decimation, emulation_dbc, run_emulation

    sensors = can_sensors()
    if not args.rate > 0:
        raise BadInput(f"--rate must be > 0 Hz, got {args.rate:g}")
    log = Path(args.log) if args.log else None
    if log is not None and log.suffix.lower() not in (".blf", ".asc"):
        raise BadInput(f"{log}: --log must end in .blf or .asc")
    dbc = Path(args.dbc) if args.dbc else None
    if dbc is not None and dbc.suffix.lower() != ".dbc":
        raise BadInput(f"{dbc}: --dbc must end in .dbc")
    for p_out in (x for x in (log, dbc) if x is not None):
        if not p_out.parent.is_dir():
            raise BadInput(f"{p_out}: directory {p_out.parent} does not exist")
    live = args.source == "live"
    src = Path(args.source) if args.source and not live else None
    # everything is checked before anything is written: the rate against the source, the bus load
    if src is not None:
        if not src.exists():
            raise BadInput(f"{src}: no such recording")
        src_rate = _source_rate(src)
        try:
            decimation(src_rate, args.rate)
        except ValueError as exc:
            raise BadInput(str(exc)) from None
    try:
        faults = Faults.parse(args.fault or [], args.seed)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    if args.source and not args.plan:
        p_send = plan([(x.instrument, 3) for x in sensors], args.rate, args.fd, args.bitrate,
                      args.data_bitrate if args.fd else None)
        if not p_send["fits"]:
            raise BadInput(refusal(p_send))
    if dbc is not None:
        dbc.write_text(emulation_dbc(sensors, args.fd))
        _log(f"wrote {dbc}: {len(sensors)} sensors, {'CAN FD' if args.fd else 'classic CAN'} layout")
        if not args.source and not args.plan:
            return EXIT_OK
    if args.plan:
        rows = []
        for fd, nom, dat in ((False, 1e6, None), (True, 1e6, 2e6), (True, 1e6, 5e6)):
            p = plan([(x.instrument, 3) for x in sensors], args.rate, fd, nom, dat)
            rows.append(p)
            if not args.json:
                kind = f"CAN FD {nom / 1e6:g}/{dat / 1e6:g} Mbit/s" if fd else f"classic CAN {nom / 1e6:g} Mbit/s"
                fit = "fits" if p["fits"] else f"does not fit: decimate by {p['decimation_to_fit']} ({p['rate_to_fit_hz']:g} Hz)"
                print(f"{kind:24s} {len(sensors)} sensors at {args.rate:g} Hz: "
                      f"{sum(x['frames_per_s'] for x in p['streams']):.0f} frames/s, load {100 * p['load']:.1f} % - {fit}")
        if args.json:
            print(json.dumps(rows))
        return EXIT_OK
    if not args.source:
        raise BadInput("give --source F.mcap (a recording to emulate) or --source live, --plan or --dbc F.dbc")
    try:
        if live:
            from twin.can_live import run_live_emulation

            rig = args.rig or load_config(args.config).rig_name
            summary = run_live_emulation(rig, args.connect or [], args.interface, args.channel, args.fd, args.rate,
                                         args.bitrate, args.data_bitrate, log, faults=faults, wait_s=args.wait,
                                         idle_exit_s=args.idle_exit, realtime=not args.fast)
        else:
            summary = run_emulation(src, args.interface, args.channel, args.fd, args.rate, args.bitrate,
                                    args.data_bitrate, log, realtime=not args.fast, faults=faults)
    except ValueError as exc:
        raise BadInput(str(exc)) from None
    except Exception as exc:  # a socketcan channel that is not there, a multicast group refused
        import can

        if not isinstance(exc, (OSError, can.CanError)):
            raise
        raise BadInput(f"--interface {args.interface} --channel {args.channel}: cannot open the bus "
                       f"({getattr(exc, 'strerror', None) or exc})") from None
    summary.pop("plan")
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"sent {summary['frames']} frames on {args.interface}:{args.channel} (bus load {100 * summary['load']:.1f} %)"
              + (f", logged to {log}" if log else "")
              + (f"; decode with {dbc}: vtrack import {log} --dbc {dbc} --out F.mcap" if log and dbc else ""))
    return EXIT_OK


def _effect_names(spec: str | None, baseline: str) -> list[str]:
    from solver_bridge.effects import BASELINE_PUBLISHED, LIBRARY, candidates

    if spec is None or spec == "all":
        return candidates(baseline)
    names = [n.strip() for n in spec.split(",") if n.strip()]
    bad = [n for n in names if n not in LIBRARY]
    if bad or not names:
        raise BadInput(f"--effects: {bad[0] if bad else spec!r} is not in the library ({', '.join(LIBRARY)})")
    for n in names:
        if n not in candidates(baseline):
            raise BadInput(f"--effects: {n}: {LIBRARY[n].modelled_by_twin}, so it is no candidate against the "
                           f"configured twin (it is one with --baseline {BASELINE_PUBLISHED})")
    return names


def cmd_gap(args: argparse.Namespace) -> int:
    from twin.gap.diagnosis import GapInputError, GapSession, check_condition, diagnose
    from twin.gap.record import RecordError, load_record
    from twin.gap.report import write_report

    cfg = load_config(args.config)
    names = _effect_names(args.effects, args.baseline)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise BadInput(f"{out}: exists and is not a directory")
    if args.workers < 1:
        raise BadInput(f"--workers must be at least 1, got {args.workers}")
    try:
        rec = load_record(args.measured)
        check_condition(rec, cfg, str(args.measured))  # before any worker starts
    except (RecordError, GapInputError) as exc:
        raise BadInput(str(exc)) from None
    executor = None
    if args.scheduler:
        try:
            from dask.distributed import Client
        except ImportError:
            raise BadInput("--scheduler needs Dask: pip install -e '.[dist]'") from None
        try:
            executor = Client(args.scheduler, timeout=10)
        except (OSError, TimeoutError, ValueError) as exc:
            raise BadInput(f"--scheduler {args.scheduler}: no Dask scheduler answers there ({exc.__class__.__name__})") from None
    sess = GapSession(cfg, args.workers, executor, args.baseline)
    try:
        d = diagnose(rec, cfg, names, n_seeds=args.seeds, session=sess,
                     progress=lambda m: print(m, file=sys.stderr, flush=True))
    except GapInputError as exc:
        raise BadInput(str(exc)) from None
    finally:
        sess.close()
    summary = write_report(d, out, str(args.measured), args.config or "default", names)
    if args.json:
        print(json.dumps({k: summary[k] for k in ("selected", "explained", "held_out_shrinkage", "where", "unexplained",
                                                  "findings", "baseline", "statement", "rejected", "acceptance_rule",
                                                  "timing_s", "twin_runs")}, default=float))
    else:
        for f in d.findings:
            print(f"check ({f.kind}, {f.channel}): {f.message}")
        for c in d.selected:
            ps = ", ".join(f"{k} = {v:.4g} +- {c.uncertainty.get(k, float('nan')):.2g}" for k, v in c.params.items())
            edge = "".join(f"; {x}" for x in c.at_edge)
            print(f"{c.verdict} by {c.name} (gap item {c.brief_item} of docs/effects.md): {ps}{edge}; where it acts "
                  f"{100 * (c.share_in_footprint or 0.0):.0f} % of the held-out gap removed, "
                  f"{100 * (c.residual_in_footprint or 0.0):.0f} % of its cells still significant")
        for c in d.rejected:
            print(f"{c.verdict} ({c.name})")
        if d.selected and d.shrinkage_held is not None:
            print(f"held-out gap shrinkage {100 * d.shrinkage_held:.0f} %")
        if any(f.blocks_fitting for f in d.findings):
            print("no effect fitted: the data's operating condition is not the file's (checks above)")
        elif not d.selected and not d.where:
            print("no candidate explains a significant gap: there is none")
        elif not d.selected:
            print("no candidate explains a significant gap")
        for u in d.unexplained[:10]:
            print(f"unexplained: {u}")
        print(f"diagnosis: {d.statement}")
        print(f"report: {out / 'index.html'} ({summary['timing_s']['total_s']:.0f} s, {summary['twin_runs']} twin runs)")
    return EXIT_OK


def cmd_gap_bench(args: argparse.Namespace) -> int:
    from twin.gap.blind import confusion_table, run_blind_check

    cfg = load_config(args.config)
    if args.cases < 1:
        raise BadInput(f"--cases must be at least 1, got {args.cases}")
    if not 1.0 <= args.duration <= 60.0:
        raise BadInput(f"--duration must be in [1, 60] s, got {args.duration:g}")
    if args.out and not Path(args.out).parent.is_dir():
        raise BadInput(f"{args.out}: directory {Path(args.out).parent} does not exist")
    if args.resume and not args.out:
        raise BadInput("--resume goes on from the --out file of an interrupted bench: give --out F.json")
    from twin.gap.blind import CheckpointError

    try:
        s = run_blind_check(cfg, args.cases, args.seed, args.duration, args.workers,
                            progress=lambda m: print(m, file=sys.stderr, flush=True), baseline=args.baseline,
                            checkpoint=Path(args.out) if args.out else None, resume=args.resume)
    except CheckpointError as exc:
        raise BadInput(str(exc)) from None
    if args.out:
        Path(args.out).write_text(json.dumps({**s, "finished": True}, indent=1, default=str))
    if args.json:
        print(json.dumps({k: v for k, v in s.items() if k != "rows"}, default=str))
    else:
        print(confusion_table(s))
        f = lambda x: "n/a" if x is None else f"{100 * x:.0f} %"  # noqa: E731
        alone = ", ".join(f"{n} {f(v)}" for n, v in s["per_effect_alone"].items() if v is not None)
        print(f"cases {s['cases']} (seed {s['seed']}, {s['duration_s']:g} s each, baseline {s['baseline']}): all effects "
              f"right {f(s['all_effects_right'])} of the library cases (combined {f(s['all_effects_right_combined'])}); "
              f"alone: {alone}; false attribution on none/outside {f(s['false_attribution_rate'])}; median held-out "
              f"shrinkage when right {f(s['median_heldout_shrinkage_when_right'])}, median parameter error "
              f"{f(s['median_param_error_of_range'])} of the prior range; {s['wall_s']:.0f} s")
        below = {n: k for n, k in s.get("below_detection", {}).items() if k}
        if below or s.get("below_detection_combined"):
            det = ", ".join(f"{n} {f(v)}" for n, v in s["per_effect_alone_detectable"].items() if v is not None)
            print(f"below detection (the planted effects left no cell nor length beyond the report's threshold): "
                  + ", ".join(f"{n} {k}" for n, k in below.items())
                  + f"{', ' if below else ''}combinations {s['below_detection_combined']}; over the detectable cases: "
                  f"all effects right {f(s['all_effects_right_detectable'])}, alone: {det}; below detection, the "
                  f"detectable effects found and nothing else {f(s.get('detectable_part_right_below_detection'))}, "
                  f"another effect named {f(s['false_attribution_below_detection'])}")
    return EXIT_OK


BASELINE_CHOICES = ("twin", "published-model")  # solver_bridge.effects.BASELINES (not imported: the CLI starts fast)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="vtrack", description="Digital twin of the TU Delft V-Track test rig.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    h = sub.add_parser("hammer", help="virtual hammer test: accelerance FRF and its peaks")
    h.add_argument("--direction", choices=["x", "y", "z"], required=True)
    h.add_argument("--sleeper", type=int, default=None, help="sleeper number 1..N (default: the sensor sleeper, 75)")
    h.add_argument("--fmin", type=float, default=100.0, help="Hz (default 100)")
    h.add_argument("--fmax", type=float, default=10000.0, help="Hz (default 10000)")
    h.add_argument("--points", type=int, default=1000, help="log-spaced frequencies (default 1000)")
    h.add_argument("--config", default=None, help=CONFIG_HELP)
    h.add_argument("--json", action="store_true")
    h.add_argument("--plot", default=None, metavar="F.png")
    h.set_defaults(func=cmd_hammer)

    m = sub.add_parser("modes", help="eigenmodes of the track")
    m.add_argument("--fmax", type=float, default=10000.0)
    m.add_argument("--config", default=None, help=CONFIG_HELP)
    m.add_argument("--json", action="store_true")
    m.add_argument("--no-cache", action="store_true", help="recompute even if cached")
    m.set_defaults(func=cmd_modes)

    c = sub.add_parser("calibrate", help="fit the rig to measured hammer-test peaks (all directions) and the P2 band")
    c.add_argument("--target", required=True, help="peak list (.json) or FRF (.csv: frequency, magnitude[, phase])")
    c.add_argument("--out", required=True, help="calibrated rig TOML to write")
    c.add_argument("--direction", choices=["all", "x", "y", "z"], default="all",
                   help="all (default): one joint fit of the x, y, z hammer peaks and the P2 band; x/y/z: that direction's track parameters alone")
    c.add_argument("--config", default=None, help="starting configuration: " + CONFIG_HELP)
    c.add_argument("--max-evals", type=int, default=80)
    c.add_argument("--global-samples", type=int, default=0, help="Sobol samples scanned before the local fit")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_calibrate)

    s = sub.add_parser("simulate", help="rolling simulation in-process, physical signals to an .npz file")
    s.add_argument("--config", default=None, help=CONFIG_HELP)
    s.add_argument("--duration", type=float, default=1.0, help="simulated seconds (default 1)")
    s.add_argument("--fs", type=float, default=None, help="output rate, Hz (default simulation.output_rate_hz, 51200)")
    s.add_argument("--out", required=True, metavar="F.npz")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_simulate)

    i = sub.add_parser("instruments", help="the rig's instruments and DAQ applied to a simulation's physical signals")
    i.add_argument("--sim", required=True, metavar="F.npz", help="output of `vtrack simulate`")
    i.add_argument("--sensors", default=None, metavar="F.toml", help="sensor list (default: the rig's)")
    i.add_argument("--config", default=None, help=CONFIG_HELP)
    i.add_argument("--daq-rate", type=float, default=None, help="DAQ sample rate, Hz (default from the sensor list)")
    i.add_argument("--compensation", action="store_true", help="switch the dynamometers' inertia compensation on")
    i.add_argument("--out", required=True, metavar="F.npz")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_instruments)

    sv = sub.add_parser("solver", help="serve the FE solver backend on the zenoh bus")
    sv.add_argument("--listen", action="append", metavar="ENDPOINT", help="listen here (the solver is then a router)")
    sv.add_argument("--connect", action="append", metavar="ENDPOINT", help="connect to a router (default tcp/127.0.0.1:7447)")
    sv.add_argument("--rig", default="vtrack1")
    sv.set_defaults(func=cmd_solver)

    r = sub.add_parser("run", help="the live twin: solver -> instruments -> zenoh (and MCAP)")
    r.add_argument("--config", default=None, help=CONFIG_HELP)
    r.add_argument("--duration", type=float, default=10.0, help="simulated seconds")
    r.add_argument("--realtime", action="store_true", help="pace publication to the wall clock")
    r.add_argument("--record", default=None, metavar="F.mcap")
    r.add_argument("--rig", default=None, help="rig name in the keys (default: the config's rig_name)")
    r.add_argument("--run", default=None, help="run id in the keys (default: r<date>-<time>)")
    r.add_argument("--listen", action="append", metavar="ENDPOINT", help="hub endpoint (default tcp/127.0.0.1:7447)")
    r.add_argument("--connect", action="append", metavar="ENDPOINT", help="join an existing router instead")
    r.add_argument("--compensation", action="store_true", help="publish the inertia-compensated dynamometer force")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=cmd_run)

    mo = sub.add_parser("monitor", help="live subscriber: every instrument to rerun (viewer or .rrd file)")
    mo.add_argument("--rig", default="vtrack1")
    mo.add_argument("--connect", action="append", metavar="ENDPOINT", help="the hub (default tcp/127.0.0.1:7447)")
    mo.add_argument("--rrd", default=None, metavar="F.rrd", help="write a rerun file (headless)")
    mo.add_argument("--spawn", action="store_true", help="open the rerun viewer")
    mo.add_argument("--seconds", type=float, default=None, help="stop after this many wall seconds")
    mo.add_argument("--idle-exit", type=float, default=None, metavar="S", help="stop S seconds after the data stops")
    mo.add_argument("--wait", type=float, default=10.0, metavar="S",
                    help="seconds to wait for the hub (`vtrack run` or `vtrack replay`) to come up (default 10)")
    mo.add_argument("--json", action="store_true")
    mo.set_defaults(func=cmd_monitor)

    rp = sub.add_parser("replay", help="publish a recording on the bus as it was recorded")
    rp.add_argument("file", metavar="F.mcap")
    rp.add_argument("--speed", type=float, default=1.0, help="time scale (2 = twice as fast)")
    rp.add_argument("--loop", action="store_true", help="start over at the end, until Ctrl-C")
    rp.add_argument("--rig", default=None, help="rig name in the keys (default: the recording's)")
    rp.add_argument("--run", default=None, help="run id in the keys (default: the recording's)")
    rp.add_argument("--listen", action="append", metavar="ENDPOINT", help="hub endpoint (default tcp/127.0.0.1:7447)")
    rp.add_argument("--connect", action="append", metavar="ENDPOINT", help="join an existing router instead")
    rp.add_argument("--lossless", action="store_true", help="never drop a block for a slow subscriber (DAQ tests)")
    rp.add_argument("--latency-qos", action="store_true",
                    help="keep idle CPUs out of halt while replaying (/dev/cpu_dma_latency = 0; needs root or a udev rule)")
    rp.add_argument("--json", action="store_true")
    rp.set_defaults(func=cmd_replay)

    im = sub.add_parser("import", help="a measured DAQ export (CSV, TDMS, MDF4, CAN log) -> rig recording")
    im.add_argument("src", metavar="SRC")
    im.add_argument("--out", required=True, metavar="F.mcap")
    im.add_argument("--map", default=None, metavar="MAP.toml", help="source channel -> rig channel, unit, scale")
    im.add_argument("--format", choices=["csv", "tdms", "mdf", "can"], default=None, help="default: from the extension")
    im.add_argument("--dbc", default=None, metavar="F.dbc", help="CAN logs: the DBC (default: recordings/vtrack.dbc)")
    im.add_argument("--rate", type=float, default=None, help="sample rate, Hz, when the file has no time base")
    im.add_argument("--condition", action="append", metavar="KEY=VALUE", help="operating condition, e.g. preload_n=4500")
    im.add_argument("--rig", default="vtrack1")
    im.add_argument("--run", default=None, help="run id (default: the file's stem)")
    im.add_argument("--json", action="store_true")
    im.set_defaults(func=cmd_import)

    ex = sub.add_parser("export", help="a rig recording -> CSV, TDMS or MDF4 (as a DAQ would export it)")
    ex.add_argument("file", metavar="F.mcap")
    ex.add_argument("--out", required=True, metavar="G.csv|G.tdms|G.mf4|G.blf|G.asc")
    ex.set_defaults(func=cmd_export)

    cp = sub.add_parser("compare", help="side-by-side spectra and band levels of two recordings (PNG, JSON, HTML)")
    cp.add_argument("a", metavar="A.mcap")
    cp.add_argument("b", metavar="B.mcap")
    cp.add_argument("--out", required=True, metavar="DIR")
    cp.add_argument("--window", choices=["full", "pass-by"], default="full",
                    help="pass-by: the rail sensor's one-span window around its sleeper")
    cp.add_argument("--json", action="store_true")
    cp.set_defaults(func=cmd_compare)

    cn = sub.add_parser("can", help="the instruments as CAN sensors on a python-can bus (DAQ testing)")
    cn.add_argument("--source", default=None, metavar="F.mcap|live",
                    help="recording to emulate, or live: the instrument streams of a running `vtrack run`")
    cn.add_argument("--rig", default=None, help="live: rig name in the keys (default: the config's rig_name)")
    cn.add_argument("--config", default=None, help="live: rig TOML file or preset (for its rig_name)")
    cn.add_argument("--connect", action="append", metavar="ENDPOINT", help="live: hub endpoint (default tcp/127.0.0.1:7447)")
    cn.add_argument("--wait", type=float, default=30.0, help="live: seconds to wait for the run's first data (default 30)")
    cn.add_argument("--idle-exit", type=float, default=2.0, help="live: stop when the streams are quiet this long, s")
    cn.add_argument("--interface", default="virtual", choices=["virtual", "udp_multicast", "socketcan"])
    cn.add_argument("--channel", default="vtrack", help="bus channel (udp_multicast: an IPv4 group, e.g. 239.74.163.2)")
    cn.add_argument("--fd", action="store_true", help="CAN FD frames (ten samples per frame)")
    cn.add_argument("--bitrate", type=float, default=1e6, help="nominal bit rate, bit/s")
    cn.add_argument("--data-bitrate", type=float, default=2e6, help="CAN FD data-phase bit rate, bit/s")
    cn.add_argument("--rate", type=float, default=1024.0,
                    help="sensor sample rate, Hz (default 1024: divides the DAQ's 25600 and 51200 Hz)")
    cn.add_argument("--log", default=None, metavar="F.blf|F.asc", help="also write every frame sent")
    cn.add_argument("--dbc", default=None, metavar="F.dbc", help="write the sensors' DBC")
    cn.add_argument("--plan", action="store_true", help="print the bus load at 1 Mbit/s classic and 2/5 Mbit/s FD")
    cn.add_argument("--fast", action="store_true", help="send as fast as possible, not at the sensors' timing")
    cn.add_argument("--fault", action="append", metavar="SPEC",
                    help="drop=P, bad_counter=P, stuck=MSG:START:DUR, bus_off=START:DUR, drift=MSG:PPM (repeatable)")
    cn.add_argument("--seed", type=int, default=0, help="seed of the faults' random draws")
    cn.add_argument("--json", action="store_true")
    cn.set_defaults(func=cmd_can)

    g = sub.add_parser("gap", help="diagnose the sim-to-real gap of a measured recording")
    g.add_argument("measured", metavar="MEASURED.mcap")
    g.add_argument("--config", default=None, help=CONFIG_HELP + "; its [condition] must be the recording's")
    g.add_argument("--effects", default="all", metavar="NAMES|all", help="comma-separated library effects (default all)")
    g.add_argument("--out", required=True, metavar="DIR", help="report directory (index.html, PNG, gap.json)")
    g.add_argument("--workers", type=int, default=2, help="local worker processes for the twin runs (default 2)")
    g.add_argument("--seeds", type=int, default=3, help="roughness seeds of the twin's control band (default 3)")
    g.add_argument("--scheduler", default=None, metavar="ADDR", help="run the twin runs on a Dask scheduler instead")
    g.add_argument("--baseline", choices=BASELINE_CHOICES, default="twin",
                   help="the twin the gap is measured against: 'twin', the configured twin as `vtrack run` streams it "
                        "(default), or 'published-model', the study's FE view (dynamometer = contact force, axle box "
                        "rigid with the axle)")
    g.add_argument("--json", action="store_true")
    g.set_defaults(func=cmd_gap)

    gb = sub.add_parser("gap-bench", help="blind check of the gap diagnosis on withheld-effect data")
    gb.add_argument("--cases", type=int, default=30)
    gb.add_argument("--seed", type=int, default=1)
    gb.add_argument("--duration", type=float, default=10.0, help="s of each case's measured recording (default 10)")
    gb.add_argument("--config", default=None, help=CONFIG_HELP)
    gb.add_argument("--workers", type=int, default=2)
    gb.add_argument("--out", default=None, metavar="F.json",
                    help="also write every case (after each case, so an interrupted bench keeps what it did)")
    gb.add_argument("--resume", action="store_true",
                    help="go on from the --out file of an interrupted bench with the same cases, seed and config")
    gb.add_argument("--baseline", choices=BASELINE_CHOICES, default="twin", help="as for `vtrack gap` (default twin)")
    gb.add_argument("--json", action="store_true")
    gb.set_defaults(func=cmd_gap_bench)

    rc = sub.add_parser("recover", help="rewrite a recording cut off by a crash as a finished MCAP file")
    rc.add_argument("file", metavar="F.mcap")
    rc.add_argument("--out", default=None, metavar="G.mcap")
    rc.set_defaults(func=cmd_recover)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    from twin.bus import BusError

    args = build_parser().parse_args(argv)
    try:
        rc = int(args.func(args))
        sys.stdout.flush()  # a reader that went away (| head) is seen here, not at exit
        return rc
    except (BadInput, ConfigError, BusError) as exc:
        print(f"vtrack: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        # the reader of stdout stopped reading (`vtrack modes | head`): not an error of
        # vtrack's, so no traceback; exit as a Unix tool killed by SIGPIPE would
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    raise SystemExit(main())
