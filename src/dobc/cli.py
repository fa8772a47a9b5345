"""The ``dobc`` command: argument parsing and error-to-exit-code only.

Exit codes: 0 success, 2 bad input (one line on stderr, no traceback), 1 anything
else (traceback only with ``--debug``).
"""

from __future__ import annotations

import argparse
import sys
import traceback
from collections.abc import Sequence

from .errors import DOBCError, InvalidParameterError

__all__ = ["main"]


def _cmd_reproduce(args: argparse.Namespace) -> int:
    import time

    from . import _io, paper

    periods = tuple(args.periods) if args.periods else paper.DEFAULT_PERIODS
    for dt in periods:
        if not dt > 0:
            raise InvalidParameterError(f"--periods must be > 0 [s], got {dt:g}")
    out = _io.output_dir(args.out)  # fail before running, not after
    start = time.perf_counter()
    exp = paper.run(periods, progress=(lambda msg: print(f"  {msg}", file=sys.stderr)))
    files = paper.write(exp, out)
    print(f"wrote {len(files)} files to {out} in {time.perf_counter() - start:.1f} s:")
    for f in files:
        print(f"  {f.name}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from . import _io, compare, scenarios

    out = _io.output_dir(args.out)
    sc = scenarios.make_scenario(
        args.robot,
        payload_kg=args.payload,
        mass_scale=args.mass_scale,
        friction=not args.no_friction,
        external_torque=not args.no_external_torque,
        duration=args.duration,
        dt=args.dt,
        locked_joints=args.locked_joints,
    )
    print(
        f"comparing {len(compare.CONFIGURATIONS)} controller x observer pairs on {sc.name}"
        f" (nv = {sc.nominal.nv}), {sc.duration:g} s at {1 / sc.dt:g} Hz",
        file=sys.stderr,
    )
    comp = compare.compare(sc, progress=lambda msg: print(f"  {msg}", file=sys.stderr))
    files = compare.write(comp, out)
    print(comp.markdown())
    print(f"wrote {', '.join(f.name for f in files)} to {out}")
    return 0


def _positive_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (x > 0 and x < float("inf")):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return x


def _nonnegative_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (x >= 0 and x < float("inf")):
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return x


def _add_reproduce(sub: argparse._SubParsersAction) -> None:
    rep = sub.add_parser(
        "reproduce",
        help="the paper's experiment: figures, report.md and metrics.json",
        description="Reproduce the paper's two-link experiment (nominal case, true plant,"
        " the ablation without observer, and sampled control at several periods).",
    )
    rep.add_argument("--out", required=True, help="output folder (created if missing)")
    rep.add_argument(
        "--periods",
        type=float,
        nargs="+",
        metavar="DT",
        help="control periods of the sampled runs [s] (default: 2e-3 1e-3 5e-4 2e-4 1e-4)",
    )
    rep.set_defaults(func=_cmd_reproduce)


def _add_compare(sub: argparse._SubParsersAction) -> None:
    cmp_ = sub.add_parser(
        "compare",
        help="every controller x observer on one scenario: CSV, markdown table, plots",
        description="Run the paper's law, the damped DOB, computed torque and PD+, each"
        " with and without a disturbance observer, on a perturbed true plant with friction"
        " and an external torque step, sampled at 1 kHz by default. Gains are chosen per"
        " robot from its inertia.",
    )
    cmp_.add_argument(
        "--robot",
        required=True,
        help="'two_link', an example-robot-data name (ur5, panda, ...) or a URDF path",
    )
    cmp_.add_argument("--out", required=True, help="output folder (created if missing)")
    cmp_.add_argument(
        "--payload", type=_nonnegative_float, metavar="KG", help="payload on the last link [kg]"
    )
    cmp_.add_argument(
        "--mass-scale", type=_positive_float, metavar="S", help="true/nominal mass ratio"
    )
    cmp_.add_argument("--duration", type=_positive_float, metavar="S", help="simulated time [s]")
    cmp_.add_argument(
        "--dt", type=_positive_float, default=1e-3, metavar="S", help="control period [s]"
    )
    cmp_.add_argument(
        "--locked-joints", nargs="+", metavar="JOINT", help="joints to lock (default: fingers)"
    )
    cmp_.add_argument("--no-friction", action="store_true", help="no friction in the true plant")
    cmp_.add_argument("--no-external-torque", action="store_true", help="no external torque step")
    cmp_.set_defaults(func=_cmd_compare)


#: One function a command, each adding its subparser; the order is that of ``--help``.
_COMMANDS = (_add_reproduce, _add_compare)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dobc", description="Disturbance-observer-based tracking control on Pinocchio."
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = parser.add_subparsers(dest="command", required=True)
    for add in _COMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``dobc`` console script."""
    parser = _parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except DOBCError as exc:
        print(f"dobc {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"dobc {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if args.debug:
            traceback.print_exc()
        print(
            f"dobc {args.command}: internal error: {type(exc).__name__}: {exc}"
            " (rerun with --debug for the traceback)",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
