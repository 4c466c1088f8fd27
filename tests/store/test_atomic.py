"""The one atomic write (pipeline.store.atomic): old file or whole new file, never a part, and
no temporary file left by a failed write."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from pipeline.store import atomic

PACKAGE = Path(__file__).resolve().parents[2] / "pipeline"


def test_bytes_text_and_writer(tmp_path: Path) -> None:
    target = tmp_path / "page.html"
    assert atomic.write_atomically(target, b"one") == target
    assert target.read_bytes() == b"one"
    atomic.write_atomically(target, "zwei \u00fc")
    assert target.read_text(encoding="utf-8") == "zwei \u00fc"
    atomic.write_atomically(target, lambda tmp: tmp.write_bytes(b"three"), fsync=True)
    assert target.read_bytes() == b"three"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["page.html"]


def test_failed_writer_keeps_old_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "entry.toml"
    target.write_text("old")

    def half_then_fail(tmp: Path) -> None:
        tmp.write_text("ne")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic.write_atomically(target, half_then_fail)
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["entry.toml"]


def test_oserror_names_the_target(tmp_path: Path) -> None:
    target = tmp_path / "entry.toml"

    def full_disk(tmp: Path) -> None:
        tmp.write_text("x")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError) as err:
        atomic.write_atomically(target, full_disk)
    assert err.value.filename == str(target)
    assert not target.exists() and not list(tmp_path.iterdir())


def test_temporary_names_are_unique_and_hidden(tmp_path: Path) -> None:
    names = {atomic.temporary_path(tmp_path / "a.npz").name for _ in range(100)}
    assert len(names) == 100
    assert all(n.startswith(".a.npz" + atomic.TMP_MARKER) for n in names)


def test_no_other_rename_into_place_in_the_package() -> None:
    """os.replace / tempfile appear in the helper only (a quarantine move of a damaged shard
    file is a rename of an existing file, not a write)."""
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        if path.name == "atomic.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr in ("replace", "mkstemp"):
                base = node.value
                if isinstance(base, ast.Name) and base.id in ("os", "tempfile"):
                    offenders.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    moves = "store/integrity/shard_files.py:"  # (quarantine: moves an existing file aside)
    assert [o for o in offenders if not o.startswith(moves)] == []
