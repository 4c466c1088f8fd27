"""A figure with mathtext draws without matplotlib's ``findfont`` warnings, with a fresh font
cache and with a stale one that lists only the system's fonts (the cache in the user's cache
directory is shared by every matplotlib installation of that user)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import matplotlib

# Draws one mathtext figure the way the figure kinds do, in a fresh process (a font cache is
# read once per process).
DRAW = """
import sys
from pipeline.figures._common import new_figure
fig = new_figure(3, 2)
ax = fig.add_subplot()
ax.plot([1, 2], [1, 2], label=r"$\\bar\\Phi \\leq 100$")
ax.set_ylabel(r"$\\dot M_{pa} / \\dot M_{goal}$ [-]")
ax.legend()
fig.savefig(sys.argv[1], format="png")
"""


def _draw(config_dir: Path) -> str:
    env = {**os.environ, "MPLCONFIGDIR": str(config_dir)}
    done = subprocess.run(
        [sys.executable, "-c", DRAW, str(config_dir / "figure.png")],
        env=env, capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    assert (config_dir / "figure.png").stat().st_size > 1000
    return done.stderr


def _cache(config_dir: Path) -> Path:
    (found,) = config_dir.glob("fontlist-v*.json")
    return found


def test_mathtext_figures_are_quiet_with_a_fresh_and_with_a_stale_font_cache(tmp_path):
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    err = _draw(fresh)
    assert "findfont" not in err, err
    # the stale cache another installation may leave: the system's fonts only, none of those
    # matplotlib ships (DejaVu, and the Computer Modern and STIX fonts mathtext falls back to)
    cache = json.loads(_cache(fresh).read_text())
    bundled = Path(matplotlib.get_data_path())
    system = [
        f for f in cache["ttflist"]
        if Path(f["fname"]).is_absolute() and bundled not in Path(f["fname"]).parents
    ]  # fmt: skip
    assert len(system) < len(cache["ttflist"])
    cache["ttflist"] = system
    stale = tmp_path / "stale"
    stale.mkdir()
    (stale / _cache(fresh).name).write_text(json.dumps(cache))
    err = _draw(stale)
    assert "findfont" not in err, err
    # the stale cache is left as it was (the figures add the fonts in memory only)
    assert json.loads(_cache(stale).read_text())["ttflist"] == system
