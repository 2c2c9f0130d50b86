"""`twist-fmi inspect`: an MCAP log's topics, counts, time range and metadata (twist_fmi.observer.mcap_log)."""
from __future__ import annotations

from twist_fmi.core.errors import TwistFmiError


NAME = 'inspect'
HELP = 'print the topics, counts, time range and metadata of an MCAP log'


def add_arguments(p):
    p.add_argument("mcap", help="an MCAP log written by twist-fmi cosim")


def run(a):
    import os
    import struct
    from mcap.exceptions import McapError
    from twist_fmi.observer import mcap_log
    if not os.path.isfile(a.mcap):
        raise TwistFmiError(f"{a.mcap}: no such file")
    try:
        text, corrupt = mcap_log.describe(a.mcap)
    except (McapError, ValueError, EOFError, struct.error) as exc:  # a corrupt or non-MCAP file
        raise TwistFmiError(f"{a.mcap}: cannot read as MCAP ({exc})") from None
    print(text)
    if corrupt:   # what reads is described above; the error names the chunks that do not
        n, off, why = corrupt[0]
        more = f" and {len(corrupt) - 1} more" if len(corrupt) > 1 else ""
        raise TwistFmiError(f"{a.mcap}: chunk {n} at byte {off} is corrupt ({why}){more}; the chunks around it "
                            f"read, and are described above")
    return 0
