"""Spec inputs that used to hang or exhaust memory (issue 33, item 9): non-regular files, files
over the size limit, and TOML whose keys make ``tomllib`` quadratic. Each is one line naming the
file, before anything is read or parsed."""

from __future__ import annotations

import os
import threading
import time
import tomllib
from pathlib import Path

import pytest

from pipeline.sweep.spec import SpecError, load_spec, parse_spec
from pipeline.sweep.spec.prescan import MAX_KEY_CHARS, MAX_KEY_PARTS, MAX_KEYS, check_toml_shape
from pipeline.sweep.spec.validation import MAX_SPEC_BYTES
from tests.cli_helpers import in_process
from tests.conftest import small_spec_text

ROOT = Path(__file__).resolve().parents[2]


def load_within(path: str, seconds: float) -> SpecError:
    """``load_spec(path)``'s SpecError, failing the test if it takes longer than ``seconds``."""
    box: list[BaseException] = []

    def target() -> None:
        try:
            load_spec(path)
        except BaseException as err:
            box.append(err)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), f"load_spec({path!r}) still running after {seconds}s"
    assert box and isinstance(box[0], SpecError), box
    return box[0]


def test_a_fifo_is_refused_without_waiting_for_a_writer(tmp_path) -> None:
    fifo = tmp_path / "spec.toml"
    os.mkfifo(fifo)
    err = load_within(str(fifo), 10)
    assert str(err) == f"{fifo}: <file>: not a regular file (a FIFO)"


def test_dev_zero_and_a_directory_are_refused_before_reading(tmp_path) -> None:
    assert str(load_within("/dev/zero", 10)) == (
        "/dev/zero: <file>: not a regular file (a character device)"
    )
    assert str(load_within(str(tmp_path), 10)) == (
        f"{tmp_path}: <file>: not a regular file (a directory)"
    )


def test_the_size_limit(tmp_path) -> None:
    spec = tmp_path / "big.toml"
    text = small_spec_text(name="big")
    spec.write_text(text + "#" * (MAX_SPEC_BYTES - len(text.encode())))
    assert spec.stat().st_size == MAX_SPEC_BYTES
    assert load_spec(spec).name == "big"  # exactly the limit: read and parsed
    with spec.open("a") as fh:
        fh.write("#")
    with pytest.raises(SpecError) as err:
        load_spec(spec)
    assert str(err.value) == (
        f"{spec}: <file>: {MAX_SPEC_BYTES + 1} bytes; a spec file is at most {MAX_SPEC_BYTES} "
        "bytes (4 MiB)"
    )


def test_a_nul_in_the_spec_path_is_one_line(tmp_path, capsys) -> None:
    out = in_process(["validate", f"{tmp_path}/a\x00b.toml"], capsys)
    assert out.returncode == 2, out
    assert out.stderr.endswith("<file>: a path cannot contain a NUL character\n"), out.stderr


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        (".".join(["a"] * 100_000) + " = 1", f"a key of more than {MAX_KEY_PARTS} dotted parts"),
        ("[" + ".".join(["a"] * 100_000) + "]", f"a key of more than {MAX_KEY_PARTS} dotted"),
        ("[[" + ".".join(["a"] * 100_000) + "]]", f"a key of more than {MAX_KEY_PARTS} dotted"),
        ("x = {" + ".".join(["a"] * 100_000) + " = 1}", f"a key of more than {MAX_KEY_PARTS}"),
        ("x = [{y = 1}, {" + "a." * 100_000 + "a = 1}]", f"a key of more than {MAX_KEY_PARTS}"),
        ('"' + "k" * 200_000 + '" = 1', f"a key longer than {MAX_KEY_CHARS} characters"),
    ],
)
def test_keys_beyond_the_bounds_are_refused_fast(line, reason, tmp_path) -> None:
    spec = tmp_path / "keys.toml"
    spec.write_text(small_spec_text(name="k") + "\n" + line + "\n")
    t0 = time.perf_counter()
    with pytest.raises(SpecError) as err:
        load_spec(spec)
    elapsed = time.perf_counter() - t0
    lineno = small_spec_text(name="k").count("\n") + 2
    assert str(err.value).startswith(f"{spec}: <toml>: line {lineno}: {reason}"), str(err.value)
    assert "docs/spec.md#limits" in str(err.value)
    assert elapsed < 5, elapsed  # tomllib alone took minutes on the 200 KB dotted key


def test_the_key_count_bound(tmp_path) -> None:
    text = (
        small_spec_text(name="n") + "[model]\n" + "".join(f"# {i}\n" for i in range(10))
    )  # comments are not keys
    assert parse_spec(text).name == "n"
    many = text + "".join(f"k{i} = 1\n" for i in range(MAX_KEYS))
    with pytest.raises(SpecError, match=rf"more than {MAX_KEYS} keys in the file"):
        parse_spec(many, path="many.toml")


def test_the_pre_scan_reads_every_shipped_spec_to_its_end() -> None:
    """The scan stops where the text stops being TOML; for valid TOML it must read to the end,
    or the keys after the point it stopped would go unchecked."""
    files = [*sorted((ROOT / "sweeps").glob("*.toml")), ROOT / "pyproject.toml"]
    assert len(files) > 3
    for path in files:
        assert check_toml_shape(path.read_text()), path


VALID_CORNERS = [
    'a = """x\\"\\"\\" y"""\nb.c = 1\n',
    'a = """x""""\nb.c = 2\n',
    "a = '''x'''''\nb.c = 2\n",
    "a = '''\nmulti # not a comment\n[not.a.table]\n'''\nb.c = 1\n",
    "x = { a = 1, b.c = [1, {d = 2}], e = {} }\n",
    'x = [\n 1, # c\n 2,\n]\n[t.u]\n[[v]]\nk = "s#"\n',
    "'q.k'.\"r\" = 1\n",
    "a = 1979-05-27T07:32:00Z\nb = +inf\nc = 1979-05-27 07:32:00Z\nd = 07:32:00\ne.f = 1\n",
    "a = [ [1,2], [\"x\",'y'], ]\r\nb = 2\r\n",
    "[ t . 'u' ]  # c\n[[ v ]]\nw = 0x1f\n",
    "a = []\nb = [ ]\nc = [\n]\nd = {}\n",
]


@pytest.mark.parametrize("text", VALID_CORNERS)
def test_the_pre_scan_follows_valid_toml_to_its_end(text) -> None:
    tomllib.loads(text)  # valid TOML
    assert check_toml_shape(text), text


def test_invalid_toml_is_left_to_tomllib(tmp_path) -> None:
    # where the scan stops, tomllib reports the syntax error itself, naming the line
    with pytest.raises(SpecError, match=r"^x.toml: <toml>: .*line 2"):
        parse_spec('name = "x"\nkey = = 1\n', path="x.toml")
