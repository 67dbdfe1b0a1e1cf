"""The wire contract as the Rust build prints it (``ehactl wire-layout --json``).

The binary is ``$EHACTL_BIN`` if set (the Rust integration test sets it), else the
repository's ``target/release/ehactl`` or ``target/debug/ehactl``.
"""

from __future__ import annotations

import functools
import json
import os
import pathlib
import subprocess
import sys

REPO = pathlib.Path(__file__).resolve().parents[3]
CLIENT = REPO / "clients" / "python"

if str(CLIENT) not in sys.path:
    sys.path.insert(0, str(CLIENT))


def ehactl_binary() -> pathlib.Path:
    """The ehactl executable to ask, or an AssertionError saying how to get one."""
    env = os.environ.get("EHACTL_BIN")
    if env:
        return pathlib.Path(env)
    for profile in ("release", "debug"):
        p = REPO / "target" / profile / "ehactl"
        if p.is_file():
            return p
    raise AssertionError(
        "no ehactl binary to read the Rust layout from: run `cargo build --release` "
        "or set EHACTL_BIN"
    )


@functools.lru_cache(maxsize=1)
def contract() -> dict:
    """The parsed ``ehactl wire-layout --json`` output."""
    out = subprocess.run(
        [str(ehactl_binary()), "wire-layout", "--json"],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout)
