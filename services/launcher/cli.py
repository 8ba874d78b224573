"""The `pcvr` command: one entry point, subcommands implemented by the services that own them.

Each subcommand lives in its owner's module and exposes ``add_arguments(parser)`` and
``run(args) -> int``; this table only wires them up, so importing the CLI stays cheap and a
subcommand's heavy imports (numba, moderngl) happen only when it runs.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from protocol import exit_codes
from protocol.dataset import DatasetError
from services.runtime.errors import UserError
from services.runtime.limits import raise_open_file_limit

#: name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "build": ("services.loader.build_cli", "build a kd-tree LoD dataset from LAS/LAZ/COPC, PLY, XYZ/CSV or E57 files"),
    "info": ("services.loader.info_cli", "summarise a dataset, or verify it with --check"),
    "export": ("services.loader.export_cli", "write a dataset (or a box or LoD levels of it) back to LAS/LAZ"),
    "synth": ("services.loader.synth_cli", "generate a synthetic urban LiDAR scene as LAS/LAZ, streamed in chunks"),
    "run": ("services.launcher.run_cli", "start every service on one or more datasets"),
    "demo": ("services.launcher.demo_cli", "build the bundled real samples and fly a scripted path over them"),
    "api": ("services.launcher.api_cli", "talk to a running pcvr over its socket API (prints JSON)"),
    "ui": ("services.ui.cli", "attach the desktop control panel to a running pcvr"),
    "bench": ("bench.cli", "run a benchmark and print its headline figures (pcvr bench --help lists them)"),
}


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows an option's default only when it says something: not for None, flags, or help
    texts that already state their default."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (
            action.default in (None, False, argparse.SUPPRESS)
            or "default" in text.lower()
            or isinstance(action, argparse._StoreConstAction)
        ):
            return text
        return super()._get_help_string(action)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pcvr",
        description="pcvr: walk through massive real point clouds in VR at 90 Hz, without meshing or thinning.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text, formatter_class=HelpFormatter)
        p.set_defaults(_module=module)
        try:
            importlib.import_module(module).add_arguments(p)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
            p.set_defaults(_missing=True)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return exit_codes.USER_ERROR
    if getattr(args, "_missing", False):
        print(f"pcvr {args.command}: not available in this build.", file=sys.stderr)
        return exit_codes.USER_ERROR
    raise_open_file_limit()
    module = importlib.import_module(args._module)
    try:
        return int(module.run(args) or 0)
    except (UserError, DatasetError) as exc:
        print(f"pcvr {args.command}: {exc}", file=sys.stderr)
        return exit_codes.USER_ERROR
    except KeyboardInterrupt:
        print(f"pcvr {args.command}: interrupted.", file=sys.stderr)
        return exit_codes.INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
