"""``--cache-dir`` and ``--cache-size``: where remote datasets' blocks are kept, for every command.

Why through the environment (``PCVR_CACHE_DIR``, ``PCVR_CACHE_SIZE``): the commands that open a
dataset run in one process (``pcvr info``, ``pcvr export``) or start services that open it again
(``pcvr run``: loader, lod, interaction, render), and every one of them reads the same two
variables through :func:`protocol.block_cache.default_cache`.
"""

from __future__ import annotations

import argparse
import os

from protocol.block_cache import DEFAULT_SIZE, default_cache_dir, parse_size
from services.runtime.errors import UserError


def add_cache_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--cache-dir",
        default=None,
        metavar="DIR",
        help=f"local cache of blocks read from s3:// and http(s):// datasets (default $PCVR_CACHE_DIR or {default_cache_dir()})",
    )
    parser.add_argument(
        "--cache-size",
        default=None,
        metavar="SIZE",
        help=f"the cache's bound, e.g. 512M, 20G, 0 for none (default $PCVR_CACHE_SIZE or {DEFAULT_SIZE // 2**30}G); least recently used blocks go first",
    )


def apply_cache_arguments(args: argparse.Namespace) -> None:
    if getattr(args, "cache_size", None) is not None:
        try:
            parse_size(args.cache_size)
        except ValueError as exc:
            raise UserError(f"--cache-size: {exc}") from None
        os.environ["PCVR_CACHE_SIZE"] = str(args.cache_size)
    if getattr(args, "cache_dir", None):
        os.environ["PCVR_CACHE_DIR"] = os.path.abspath(os.path.expanduser(args.cache_dir))
