"""Command line: `telesar experiment NAME [--json] [--plot DIR]`, `telesar serve`,
`telesar replay FILE`, `telesar sweep SPEC`."""

from __future__ import annotations

import argparse
import json
import sys


def _experiment(args: argparse.Namespace) -> int:
    from telesar.experiments import registry, report
    from telesar.experiments.parallel import run_many

    names = registry.paper_names() if args.name == "all" else [args.name]
    results = run_many(names)  # raises with the valid names; one process per core
    if args.plot:
        from telesar.experiments import figures

        for name in names:
            for fig in figures.write(results[name], args.plot):
                print(f"wrote {', '.join(fig['files'])}: {fig['title']}", file=sys.stderr)
    if args.json:
        out = results[names[0]] if args.name != "all" else results
        print(json.dumps(out, allow_nan=False))
    else:
        for name in names:
            print(report.format_table(results[name]))
            print()
    return 0


def _serve(args: argparse.Namespace) -> int:
    from telesar.api.server import serve

    serve(host=args.host, port=args.port)
    return 0


def _replay(args: argparse.Namespace) -> int:
    import time

    from telesar.recording import checks
    from telesar.recording.replay import replay

    t0 = [time.monotonic()]

    def progress(done: int, total: int) -> None:
        # At most one line a second on stderr (stdout keeps the report / the JSON).
        if done == total or time.monotonic() - t0[0] >= 1.0:
            t0[0] = time.monotonic()
            print(
                f"replay: {done}/{total} ticks ({100 * done / max(total, 1):.0f} %)",
                file=sys.stderr,
                flush=True,
            )

    try:  # every bad file: one line and the exit code of its class (telesar.recording.checks)
        checks.load(args.file, max_ticks=int(args.max_seconds * 1000))
        report = replay(args.file, progress=None if args.quiet else progress)
    except checks.RecordingError as exc:
        print(f"telesar: {exc}", file=sys.stderr)
        return exc.code
    except Exception as exc:  # an input the session refuses on the way
        bad = checks.BadContentError(args.file, f"{type(exc).__name__}: {exc}".splitlines()[0][:300])
        print(f"telesar: {bad}", file=sys.stderr)
        return bad.code
    d = report.as_dict()
    if args.json:
        print(json.dumps(d))
    else:
        print(
            f"replayed {d['path']}: {d['ticks']} ticks, {d['states']} recorded states"
            f"{'' if d['complete'] else ' (file cut short: replayed up to its last flushed chunk)'}"
        )
        for key, value in d["deviation"].items():
            print(f"  max |replay - recorded| {key:<6} {value:.3g} {d['units'][key]}")
        if not d["versions_match"]:
            print(f"  note: recorded with {d['recorded_versions']}, replayed with other versions")
    return 0 if report.max_deviation <= args.tolerance else 1


def _sweep(args: argparse.Namespace) -> int:
    """`telesar sweep SPEC` (issue 10): a grid of contact runs -> table + plots."""
    from pathlib import Path

    from telesar.experiments import sweep

    runs = sweep.grid(sweep.load_spec(args.spec))
    rows = sweep.run(runs, args.backend, args.address, args.workers, sweep.print_progress)
    out = Path(args.out)
    table = sweep.write_table(rows, out / f"sweep.{args.format}")
    plots = sweep.write_plots(rows, out)
    summary = {
        "runs": len(rows),
        "stable": sum(bool(r["stable"]) for r in rows),
        "table": str(table),
        "plots": [str(p) for p in plots],
    }
    print(
        json.dumps(summary)
        if args.json
        else f"{summary['runs']} runs ({summary['stable']} stable) -> {table}"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="telesar", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("experiment", help="run one of the experiments headless (E1..E7, all)")
    p.add_argument("name", help="E1, E2, E3, E4, E5, E6, E7, or all (the paper's E1-E6)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--plot",
        metavar="DIR",
        default=None,
        help="also write the paper's figures as we reproduce them (PNG, SVG, and CSV of their series) to DIR",
    )
    p.set_defaults(func=_experiment)
    p = sub.add_parser("serve", help="start the console server")
    p.add_argument("--host", default=None, help="bind address (default from TELESAR_HOST or 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (default from TELESAR_PORT or 8000)")
    p.set_defaults(func=_serve)
    p = sub.add_parser("replay", help="re-run an MCAP recording headless and report the deviation")
    p.add_argument("file", help="a .mcap recording")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument(
        "--tolerance",
        type=float,
        default=1e-6,
        help="largest deviation accepted, in each signal's unit (exit 1 beyond it)",
    )
    p.add_argument(
        "--max-seconds",
        type=float,
        default=7200.0,
        help="longest recording replayed [s of sim time] (exit 6 beyond it; exit codes: README)",
    )
    p.set_defaults(func=_replay)
    p = sub.add_parser("sweep", help="run a grid of contact runs under delay: table and plots")
    p.add_argument("spec", help="a .json/.toml sweep spec or inline JSON (telesar.experiments.sweep)")
    p.add_argument(
        "--out", default="sweep-out", help="output directory (table, stability.png, force_vs_delay.png)"
    )
    p.add_argument("--format", choices=("parquet", "csv"), default="parquet", help="table format")
    p.add_argument("--backend", default="local", help="local (processes), dask or ray")
    p.add_argument(
        "--address",
        default=None,
        help="the cluster: a Dask scheduler (tcp://HOST:PORT), a Ray cluster (HOST:PORT, "
        "ray://HOST:PORT or auto); default: a local cluster started for the sweep",
    )
    p.add_argument(
        "--workers", type=int, default=None, help="processes (local) or the size of a local dask/ray cluster"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_sweep)
    args = parser.parse_args(argv)
    from telesar.errors import TelesarError

    try:
        return int(args.func(args))
    except (TelesarError, FileNotFoundError, ValueError) as exc:
        print(f"telesar: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
