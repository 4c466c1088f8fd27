"""One-line errors for inputs that used to end in a traceback, a wrong exit status or a wrong
culprit (issue 33, items 10 and 12): `run --connect-timeout inf`, `tls-certs` validities and
subjectAltNames (all checked before any file is written), 5000-character run names,
`validate --store FILE`, `validate | head -1`, and `workers = 100000`."""

from __future__ import annotations

import datetime
import subprocess
import sys
from pathlib import Path

import pytest

from tests.cli_helpers import in_process
from tests.conftest import small_spec_text

ROOT = Path(__file__).resolve().parents[2]
CASCADE = str(Path(sys.executable).with_name("cascade"))


def one_error_line(out: subprocess.CompletedProcess) -> str:
    assert out.stderr.count("\n") == 1, out.stderr
    assert out.stderr.startswith("cascade: error: "), out.stderr
    assert "Traceback" not in out.stderr
    return out.stderr.removeprefix("cascade: error: ").rstrip("\n")


# ---------------------------------------------------------------- run --connect-timeout


@pytest.mark.parametrize("value", ["inf", "nan", "1e300", "-inf", "0", "86401"])
def test_connect_timeout_must_be_a_bounded_number_of_seconds(value, tmp_path, capsys) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(small_spec_text(name="ct"))
    store = tmp_path / "r"
    out = in_process(
        [
            *["run", str(spec), "--store", str(store), "--scheduler", "tcp://127.0.0.1:1"],
            f"--connect-timeout={value}",
        ],
        capsys,
    )
    assert out.returncode == 2, out
    line = one_error_line(out)
    assert line.startswith("argument --connect-timeout: must be "), line
    assert not store.exists()


# ---------------------------------------------------------------- tls-certs

TLS_REFUSALS = [
    (["--days", "-1"], "argument --days: must be a whole number of days from 1 to 36500, got -1"),
    (["--days", "0"], "argument --days: must be a whole number of days from 1 to 36500, got 0"),
    (["--days", "99999999999"], "argument --days: must be a whole number of days from 1 to 36500"),
    (["--days", "1.5"], "argument --days: not a whole number of days: '1.5'"),
    (
        ["--hostnames", "café.example"],
        "--hostnames: 'café.example' is not ASCII: a DNS name in a certificate is ASCII; write "
        "it as IDNA: xn--caf-dma.example",
    ),
    (["--hostnames", ",,,"], "--hostnames: no host name given"),
    (["--hostnames", "a b"], "--hostnames: 'a b' is neither an IP address nor a DNS name"),
    (["--hostnames", "a" * 300], "--hostnames: 'aaaa"),
    (["--hostnames", "a" * 64 + ".example"], "has a label of 64 characters; at most 63"),
    (["--hostnames", "999.1.1.1"], "--hostnames: '999.1.1.1' is not a valid IP address"),
    (["--hostnames", "localhost,-bad.example"], "'-bad.example' is neither an IP address"),
    (["--hostnames", "a..b"], "'a..b' is neither an IP address nor a DNS name"),
    (["--hostnames", "x\ny"], "'x\\ny' is neither an IP address nor a DNS name"),
]


@pytest.mark.parametrize(("args", "message"), TLS_REFUSALS)
def test_tls_certs_refuses_before_writing_anything(args, message, tmp_path, capsys) -> None:
    directory = tmp_path / "certs"
    out = in_process(["tls-certs", str(directory), *args], capsys)
    assert out.returncode == 2, out
    assert message in one_error_line(out)
    assert not directory.exists()  # nothing written, not even the directory
    # so a corrected re-run works: nothing is left to refuse to overwrite
    out = in_process(["tls-certs", str(directory), "--days", "2"], capsys)
    assert out.returncode == 0, out.stderr


def test_tls_certs_validity_and_names_are_what_was_asked(tmp_path, capsys) -> None:
    from cryptography import x509

    directory = tmp_path / "certs"
    hosts = "Node-1.example.org,10.0.0.7,::1, localhost "
    out = in_process(["tls-certs", str(directory), "--days", "1", "--hostnames", hosts], capsys)
    assert out.returncode == 0, out.stderr
    for role in ("ca", "scheduler", "worker", "client"):
        cert = x509.load_pem_x509_certificate((directory / f"{role}.pem").read_bytes())
        valid = cert.not_valid_after_utc - cert.not_valid_before_utc
        assert valid == datetime.timedelta(days=1), role
        assert cert.not_valid_after_utc > datetime.datetime.now(datetime.UTC)
    cert = x509.load_pem_x509_certificate((directory / "worker.pem").read_bytes())
    sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert sans.get_values_for_type(x509.DNSName) == ["Node-1.example.org", "localhost"]
    assert [str(a) for a in sans.get_values_for_type(x509.IPAddress)] == ["10.0.0.7", "::1"]


def test_the_certificate_checks_hold_for_the_python_api_too(tmp_path) -> None:
    from pipeline.sweep.cluster.certificates import CertificateRequestError, write_certificates

    for kwargs in ({"days": 0}, {"days": True}, {"hostnames": []}, {"hostnames": ["a b"]}):
        with pytest.raises(CertificateRequestError):
            write_certificates(tmp_path / "c", **kwargs)  # type: ignore[arg-type]
        assert not (tmp_path / "c").exists()


# ---------------------------------------------------------------- item 12


@pytest.mark.parametrize(
    "command",
    [
        ["verify"],
        ["reevaluate"],
        ["report"],
        ["explore"],
        ["catalog", "show"],
        ["catalog", "rm"],
        ["plot", "imf", "-o", "x.png"],
    ],
)
def test_a_5000_character_run_name_is_a_usage_error(command, tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    name = "a" * 5000
    argv = [*command[:2], name, *command[2:]] if command[0] == "plot" else [*command, name]
    out = in_process(argv, capsys)
    assert out.returncode == 2, out
    line = one_error_line(out)
    assert "5000 characters" in line, line
    assert len(line) < 400, line  # the name is not echoed whole


def test_validate_refuses_a_store_that_is_a_file(tmp_path, capsys) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(small_spec_text(name="vf"))
    store = tmp_path / "file"
    store.write_text("not a directory")
    out = in_process(["validate", str(spec), "--store", str(store)], capsys)
    assert out.returncode == 1, out  # as `cascade run` says of it
    assert one_error_line(out) == f"--store {store}: is a file, not a directory"
    assert out.stdout == ""


def test_validate_into_a_closed_pipe_exits_quietly(tmp_path) -> None:
    """`cascade validate ... | head -1`: the reader stops reading; cascade stops without a word,
    with the status a shell reports for a tool SIGPIPE ended (the process boundary is the test:
    the pipe is the real one)."""
    proc = subprocess.Popen(
        [CASCADE, "validate", str(ROOT / "sweeps" / "quickstart.toml")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # before anything is written: every write finds no reader
    with proc.stderr:
        err = proc.stderr.read()
    assert proc.wait(timeout=120) == 141
    assert err == ""


def test_too_many_workers_are_blamed_not_the_bins(tmp_path, capsys) -> None:
    spec = tmp_path / "w.toml"
    spec.write_text(small_spec_text(name="w") + "\n[cluster]\nworkers = 100000\n")
    out = in_process(["validate", str(spec)], capsys)
    assert out.returncode == 2, out
    line = one_error_line(out)
    assert line.startswith(f"{spec}: cluster.workers: 100000 workers share this machine's memory")
    assert "workers fit" in line and "cascade.bins" not in line
    spec.write_text(small_spec_text(name="w"))
    out = in_process(
        ["run", str(spec), "--store", str(tmp_path / "r"), "--workers", "100000"], capsys
    )
    assert out.returncode == 2, out
    assert one_error_line(out).startswith(f"{spec}: --workers: 100000 workers share")
    assert not (tmp_path / "r").exists()


def test_a_spec_too_big_for_one_worker_still_blames_the_bins(tmp_path, capsys) -> None:
    """Fewer workers would not help here: the message keeps naming the spec's size."""
    text = small_spec_text(name="big").replace("bins = 64", "bins = 20000")
    spec = tmp_path / "big.toml"
    spec.write_text(text.replace("levels = 10\n", "levels = 60\n") + "\n[cluster]\nworkers = 1\n")
    out = in_process(["validate", str(spec)], capsys)
    assert out.returncode == 2, out
    assert one_error_line(out).startswith(f"{spec}: cascade.bins: a reduce task needs about")
