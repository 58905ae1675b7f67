"""``dmdbench sweep SPEC.toml -o DIR``: the product of a spec's lists on Dask (workflows.sweep)."""

from __future__ import annotations

import sys
from pathlib import Path

from dmdbench.cli import arguments
from dmdbench.contracts.limits import MAX_SCHEDULER_CONNECT_S, SCHEDULER_CONNECT_S


def add_parser(sub) -> None:
    p = sub.add_parser("sweep", help="the full product of a sweep spec's lists, each point one "
                                     "run through the chain, on Dask (here or on a cluster)")
    p.add_argument("spec", help="sweep spec TOML: a [sweep] table of lists (sequences, "
                                "plane_times_us, configs, photons, encodings, seeds, median)")
    arguments.add_output(p, "folder for points.jsonl, results.h5, summary.json, summary.png")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=arguments.positive_int, default=None, metavar="N",
                       help="worker processes of the local cluster (default the core count)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="an existing Dask scheduler, tcp://HOST:PORT, e.g. "
                            "tcp://127.0.0.1:8786 (started with `dask scheduler` and "
                            "`dask worker ADDRESS`; default: a local cluster)")
    p.add_argument("--connect-timeout-s", type=arguments.number(
                       "a number of seconds", gt=0, le=MAX_SCHEDULER_CONNECT_S),
                   default=SCHEDULER_CONNECT_S, metavar="S",
                   help="give up on --scheduler unless it answers within S seconds, whatever "
                        f"listens there (default {SCHEDULER_CONNECT_S:g})")
    arguments.add_backend(p)
    arguments.add_json(p, 'print only {"points": [...]} as JSON on stdout')
    p.add_argument("--resume", action="store_true",
                   help="keep the finished points in DIR and compute only the missing ones "
                        "(and those whose sequence or bench config changed since)")
    arguments.add_force(p)
    p.set_defaults(func=main)


def main(args) -> int:
    """Check the scheduler's address, load the spec and its bench configs (once, here), run
    the sweep (it claims the folder), print the summary."""
    from dmdbench.bench.config import load_config
    from dmdbench.scheduler import scheduler_address
    from dmdbench.workflows.sweep import (
        Cluster,
        format_summary,
        json_report,
        load_spec,
        preflight,
        run_sweep,
    )

    out = Path(args.output)
    scheduler = scheduler_address(args.scheduler) if args.scheduler else None
    spec = load_spec(args.spec)
    preflight(spec, out, force=args.force, resume=args.resume)  # before any cluster starts
    configs = {name: load_config(spec.resolve(name)) for name in spec.configs}
    cluster = Cluster(args.workers, scheduler, args.connect_timeout_s)
    result = run_sweep(spec, out, configs=configs, cluster=cluster, backend=args.backend,
                       resume=args.resume, force=args.force,
                       progress=None if not args.json else _stderr_line)
    print(json_report(result) if args.json else format_summary(result, out))
    return 0


def _stderr_line(line: str) -> None:
    print(line, file=sys.stderr, flush=True)
