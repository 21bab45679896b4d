"""``python -m promp_rollout reproduce [--quick] [--seeds N] [--set K=V]... [--only ID,..]
[--out DIR] [--backend local|ray] [--address A] [--threads-per-run T] [--force]``: chapter 4
as ``promp-rollout reproduce`` runs it, locally or as Ray tasks (one per (preset, seed)
pair), into the same runs.jsonl and report."""

import argparse
import sys

from . import PrompRolloutError, reproduce


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m promp_rollout")
    commands = parser.add_subparsers(dest="command", required=True)
    r = commands.add_parser("reproduce", help="chapter 4 of the thesis, as promp-rollout reproduce")
    r.add_argument("--quick", action="store_true", help="the smoke-test scale (100 rollouts, 1 seed, 2 sets)")
    r.add_argument("--seeds", type=int, default=None, help="seeds per experiment [default: 5; --quick: 1]")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="set one key of every preset")
    r.add_argument("--only", default="", metavar="ID,..", help="only these experiments, comma-separated")
    r.add_argument("--out", default="out/reproduce", help="output directory [default: out/reproduce]")
    r.add_argument("--backend", choices=["local", "ray"], default="local", help="where the pairs run [default: local]")
    r.add_argument("--address", default=None, help="the Ray cluster (HEAD:PORT) [default: a private local one]")
    r.add_argument("--threads-per-run", type=int, default=1, help="threads (and Ray CPUs) per pair [default: 1]")
    r.add_argument("--force", action="store_true", help="start over: empty --out's runs.jsonl first")
    a = parser.parse_args(argv)
    only = [x for x in a.only.split(",") if x]
    try:
        result = reproduce(quick=a.quick, seeds=a.seeds, set=a.set, only=only, out=a.out, backend=a.backend,
                           address=a.address, threads_per_run=a.threads_per_run, resume=not a.force)
    except (PrompRolloutError, ValueError, ImportError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print("| figure | matches the thesis: thesis' controller | project's controller | why (thesis' controller) |")
    print("|---|---|---|---|")
    for line in result["table"]:
        print(line)
    print(f"wall {result['wall_seconds']:.0f} s; wrote {', '.join(result['written'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
