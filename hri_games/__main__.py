"""``python -m hri_games``: the ``hri-games`` command line (same arguments, same exit codes).

It runs what the ``hri-games`` console script runs, found through the installed distribution's
entry point, so the two cannot drift apart. The command line lives above the core (it drives
the benchmarks): it is imported only when this module runs, never by ``import hri_games``.
"""

from __future__ import annotations

import sys
from importlib import metadata

SCRIPT = "hri-games"


def cli_main():
    """The ``main`` function behind the ``hri-games`` console script."""
    found = metadata.entry_points(group="console_scripts", name=SCRIPT)
    for entry in found:
        if entry.dist is None or entry.dist.name.replace("_", "-").lower() == "hri-games":
            return entry.load()
    raise ModuleNotFoundError(
        f"python -m hri_games: no {SCRIPT!r} console script is installed; install the package "
        "(pip install . or make dev) so its command line is found"
    )


if __name__ == "__main__":
    sys.exit(cli_main()())
