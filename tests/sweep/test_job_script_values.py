"""Values that reach a SLURM job script (issue 33, item 1): every hostile value is refused with one
line naming its source before anything is rendered, and an allowed value adds exactly the script
line it was given for, nothing else.

The scripts are the two the pipeline writes: the worker job's (dask-jobqueue's ``SLURMJob``, as
``SLURMCluster.job_script()`` renders it for ``cascade run --cluster slurm``) and the client job's
(``cascade sbatch``)."""

from __future__ import annotations

import dataclasses
import shlex
import subprocess
from pathlib import Path

import dask
import dask_jobqueue  # noqa: F401  (its packaged defaults in place before dask.config.set)
import pytest

from pipeline.sweep.cluster import (
    ClusterError,
    render_sbatch,
    render_worker_job_script,
    resolve_settings,
)
from pipeline.sweep.cluster.slurm import slurm_job_kwargs
from pipeline.sweep.cluster_settings import job_directories
from pipeline.sweep.spec import parse_spec
from tests.cli_helpers import in_process
from tests.conftest import small_spec_text

#: Each hostile value, in every setting that reaches a job script.
HOSTILE = [
    "normal\ntouch pwned",
    "normal\r\n#SBATCH --uid=0",
    "q;touch pwned",
    "q$(touch pwned)",
    "q`touch pwned`",
    "q'x",
    'q"x',
    "q x",
    "q\x00",
    "q\x1b[2J",
    "q|x",
    "q&&x",
    "q>x",
    "q\\x",
    "q#x",
    "q%j",
    "qé",
]
#: The settings (and their flags) whose values a job script holds.
SCRIPT_SETTINGS = {
    "queue": "--queue",
    "account": "--account",
    "interface": "--interface",
    "log_directory": None,
    "shared_temp_directory": None,
}
CONFIG_KEYS = {
    "queue": "jobqueue.slurm.queue",
    "account": "jobqueue.slurm.account",
    "interface": "jobqueue.slurm.interface",
    "log_directory": "jobqueue.slurm.log-directory",
    "shared_temp_directory": "jobqueue.slurm.shared-temp-directory",
}


def table(text: str):
    return parse_spec(small_spec_text() + "\n[cluster]\n" + text, path="s.toml").cluster


def toml_string(value: str) -> str:
    """``value`` as a TOML basic string (control characters escaped as TOML allows)."""
    out = []
    for ch in value:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _hostile_for(name: str) -> list[str]:
    # a path setting allows "/" and its names, so its hostile values start like a path
    return [f"/scratch/{v}" if name.endswith("directory") else v for v in HOSTILE]


@pytest.mark.parametrize("name", sorted(SCRIPT_SETTINGS))
def test_every_hostile_value_is_refused_from_every_source(name) -> None:
    flag = SCRIPT_SETTINGS[name]
    for value in _hostile_for(name):
        errors = []
        if flag is not None:
            with pytest.raises(ClusterError) as err:
                resolve_settings({"backend": "slurm", name: value}, table(""))
            errors.append((str(err.value), f"{flag}: "))
        with pytest.raises(ClusterError) as err:
            resolve_settings(
                {"backend": "slurm"}, table(f"{name} = {toml_string(value)}"), spec_path="s.toml"
            )
        errors.append((str(err.value), f"s.toml: cluster.{name}: "))
        with dask.config.set({CONFIG_KEYS[name]: value}), pytest.raises(ClusterError) as err:
            resolve_settings({"backend": "slurm"}, table(""))
        errors.append((str(err.value), f"Dask config {CONFIG_KEYS[name]}: "))
        for message, prefix in errors:
            assert message.startswith(prefix), (value, message)
            assert message.isprintable(), (value, message)  # one line, no control character
            assert "must be" in message, message


def test_the_message_says_what_is_wrong() -> None:
    with pytest.raises(ClusterError) as err:
        resolve_settings({"backend": "slurm", "queue": "normal\ntouch pwned"}, table(""))
    assert str(err.value) == (
        "--queue: 'normal\\ntouch pwned' contains a newline; must be SLURM partition names: "
        "letters, digits, _ . - (several: comma-separated)"
    )
    with pytest.raises(ClusterError, match=r"^--account: 'a;b' contains ';'; must be a SLURM"):
        resolve_settings({"backend": "slurm", "account": "a;b"}, table(""))
    with pytest.raises(ClusterError, match=r"^--queue: 'a,,b' contains an empty name between"):
        resolve_settings({"backend": "slurm", "queue": "a,,b"}, table(""))
    with pytest.raises(ClusterError, match=r"^--interface: must be at most 15 characters, got 16"):
        resolve_settings({"backend": "slurm", "interface": "x" * 16}, table(""))
    # a long value is not echoed whole
    with pytest.raises(ClusterError) as err:
        resolve_settings({"backend": "slurm", "queue": "q" * 900 + ";"}, table(""))
    assert len(str(err.value)) < 300, str(err.value)


def test_a_spec_queue_with_a_newline_fails_validate_and_sbatch(tmp_path, capsys) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(small_spec_text(name="inj") + '\n[cluster]\nqueue = "normal\\ntouch pwned"\n')
    for command in (["validate", str(spec)], ["sbatch", str(spec)]):
        out = in_process(command, capsys)
        assert out.returncode == 2, out
        assert out.stdout == ""
        assert out.stderr == (
            f"cascade: error: {spec}: cluster.queue: 'normal\\ntouch pwned' contains a newline; "
            "must be SLURM partition names: letters, digits, _ . - (several: comma-separated)\n"
        )


@pytest.mark.parametrize("value", HOSTILE)
def test_cascade_sbatch_refuses_hostile_flags(value, tmp_path, capsys, monkeypatch) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(small_spec_text(name="inj"))
    monkeypatch.chdir(tmp_path)
    for flag in ("--queue", "--account", "--interface"):
        out = in_process(["sbatch", str(spec), flag, value], capsys)
        assert out.returncode == 2, (flag, out)
        assert out.stdout == "", (flag, out.stdout)
        assert out.stderr.startswith(f"cascade: error: {flag}: "), out.stderr
        assert out.stderr.count("\n") == 1, out.stderr
    store = f"{tmp_path}/r{value}"
    out = in_process(["sbatch", str(spec), "--store", store], capsys)
    assert out.returncode == 2, out
    assert out.stdout == ""
    assert out.stderr.startswith("cascade: error: --store "), out.stderr
    assert out.stderr.count("\n") == 1, out.stderr


def test_cascade_sbatch_refuses_a_working_directory_a_directive_cannot_name(
    tmp_path, capsys, monkeypatch
) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(small_spec_text(name="wd"))
    odd = tmp_path / "a b"
    odd.mkdir()
    monkeypatch.chdir(odd)
    out = in_process(["sbatch", str(spec), "--store", str(tmp_path / "r")], capsys)
    assert out.returncode == 2, out
    assert out.stdout == ""
    assert out.stderr == (
        f"cascade: error: the current directory: {str(odd)!r} contains a space; must be a path "
        "written into the job script: letters, digits and _ . , : @ + = / -\n"
    )


def test_the_renders_check_settings_made_without_the_resolution() -> None:
    good = resolve_settings({"backend": "slurm"}, table(""))
    for name in ("queue", "account", "interface", "walltime", "memory"):
        bad = dataclasses.replace(good, **{name: "x\ntouch pwned"}, sources={})
        with pytest.raises(ClusterError, match=rf"^{name}: "):
            render_worker_job_script(bad, "tls://10.0.0.1:8786", "/scratch/logs")
        with pytest.raises(ClusterError, match=rf"^{name}: "):
            render_sbatch("/s.toml", bad, [], name="n", store_dir="/r", python="py", workdir="/w")
    with pytest.raises(ClusterError, match=r"^log directory: '/l\\nx' contains a newline"):
        render_worker_job_script(good, "tls://10.0.0.1:8786", "/l\nx")


def test_a_hostile_store_directory_is_refused_for_the_job_directories(tmp_path) -> None:
    settings = resolve_settings({"backend": "slurm"}, table(""))
    for value in HOSTILE:
        with pytest.raises(ClusterError) as err:
            job_directories(tmp_path / f"r{value}", "n", settings)
        assert str(err.value).startswith("--store "), str(err.value)
        assert str(err.value).isprintable()
    # Both directories given elsewhere: the store's path is in no job script.
    placed = resolve_settings(
        {"backend": "slurm"}, table('log_directory = "/l"\nshared_temp_directory = "/t"')
    )
    assert job_directories(tmp_path / "r x", "n", placed) == ("/l", Path("/t"))


def test_tls_files_are_script_paths_with_slurm_only(tmp_path) -> None:
    flags = {"tls_ca_file": "/c a.pem", "tls_cert": "/c.pem", "tls_key": "/k.pem"}
    with pytest.raises(ClusterError, match=r"^--tls-ca-file: '/c a.pem' contains a space"):
        resolve_settings({"backend": "slurm", **flags}, table(""))
    # a running scheduler's client reads them itself: no job script names them
    got = resolve_settings({"scheduler": "tls://h:1", **flags}, table(""))
    assert got.tls_ca_file == "/c a.pem"


@pytest.mark.parametrize(
    "key", ["job-extra-directives", "job-script-prologue", "worker-extra-args"]
)
def test_dask_script_text_must_be_one_line_per_item(key) -> None:
    with (
        dask.config.set({f"jobqueue.slurm.{key}": ["--ok", "fine\ntouch pwned"]}),
        pytest.raises(ClusterError) as err,
    ):
        resolve_settings({"backend": "slurm"}, table(""))
    assert str(err.value) == (
        f"Dask config jobqueue.slurm.{key}[1]: 'fine\\ntouch pwned' contains a newline; "
        "must be one line"
    )
    with (
        dask.config.set({"jobqueue.slurm.python": "py\nrm -rf x"}),
        pytest.raises(ClusterError, match=r"^Dask config jobqueue.slurm.python: "),
    ):
        resolve_settings({"backend": "slurm"}, table(""))


# ---------------------------------------------------------------- allowed values, exact scripts

ALLOWED = {
    "queue": ("normal,debug-2.x", ["#SBATCH -p normal,debug-2.x"]),
    "account": ("astro_lab.1-a", ["#SBATCH -A astro_lab.1-a"]),
}


def _worker_script(settings, log_directory: str = "/scratch/u-1/logs") -> list[str]:
    return render_worker_job_script(settings, "tls://10.0.0.1:8786", log_directory).splitlines()


def test_an_allowed_value_adds_only_its_own_line_to_the_worker_script() -> None:
    base_settings = resolve_settings({"backend": "slurm"}, table(""))
    base = _worker_script(base_settings)
    for name, (value, lines) in ALLOWED.items():
        got = _worker_script(resolve_settings({"backend": "slurm", name: value}, table("")))
        assert [ln for ln in got if ln not in base] == lines, name
        assert [ln for ln in base if ln not in got] == [], name
    # the interface is one more pair of words on the command line, nothing else
    got = _worker_script(resolve_settings({"backend": "slurm", "interface": "ib0:1"}, table("")))
    assert len(got) == len(base)
    changed = [(a, b) for a, b in zip(base, got, strict=True) if a != b]
    assert len(changed) == 1
    before, after = (shlex.split(x) for x in changed[0])
    assert after == [*before, "--interface", "ib0:1"]
    # the log directory is in the -e and -o lines only, as one word
    got = _worker_script(base_settings, "/scratch/u-1/a@b+c=d,e:f")
    diff = [ln for ln in got if ln not in base]
    assert diff == [
        "#SBATCH -e /scratch/u-1/a@b+c=d,e:f/cascade-worker-%J.err",
        "#SBATCH -o /scratch/u-1/a@b+c=d,e:f/cascade-worker-%J.out",
    ]


def test_slurm_cluster_job_script_holds_only_the_lines_asked_for(tmp_path) -> None:
    """The script ``cascade run --cluster slurm`` submits: ``SLURMCluster.job_script()`` with the
    options :func:`slurm_job_kwargs` derives from the settings."""
    from dask_jobqueue import SLURMCluster

    settings = resolve_settings(
        {"backend": "slurm", "queue": "normal,debug", "account": "astro", "interface": "lo"},
        table(""),
    )
    log_directory = str(tmp_path / "logs")
    kwargs = slurm_job_kwargs(settings, log_directory)
    with SLURMCluster(
        job_name="cascade-x",
        shared_temp_directory=str(tmp_path),
        scheduler_options={"dashboard_address": "127.0.0.1:0"},
        silence_logs="error",
        **kwargs,
    ) as cluster:
        script = cluster.job_script()
    lines = script.splitlines()
    directives = [ln for ln in lines if ln.startswith("#SBATCH")]
    assert directives == [
        "#SBATCH -J cascade-x",
        f"#SBATCH -e {log_directory}/cascade-x-%J.err",
        f"#SBATCH -o {log_directory}/cascade-x-%J.out",
        "#SBATCH -p normal,debug",
        "#SBATCH -A astro",
        "#SBATCH -n 1",
        "#SBATCH --cpus-per-task=1",
        "#SBATCH --mem=4G",
        "#SBATCH -t 00:30:00",
    ]
    body = [ln for ln in lines if ln.strip() and not ln.startswith("#")]
    assert len(body) == 1, body  # the worker's command and nothing else
    words = shlex.split(body[0])
    assert words[words.index("--interface") + 1] == "lo"
    assert all(w.isprintable() and not set(w) & set(";|&$`'\"<>") for w in words), words


def test_an_allowed_value_adds_only_its_own_line_to_the_sbatch_script() -> None:
    def render(settings) -> list[str]:
        text = render_sbatch(
            "/hpc/u/s.toml",
            settings,
            ["--store", "/r"],
            name="n",
            store_dir="/r",
            python="/py",
            workdir="/hpc/u/w",
        )
        bash = subprocess.run(["bash", "-n"], input=text, text=True, capture_output=True)
        assert bash.returncode == 0, bash.stderr
        return text.splitlines()

    base = render(resolve_settings({"backend": "slurm"}, table("")))
    for name, option in (("queue", "--partition"), ("account", "--account")):
        value = ALLOWED[name][0]
        got = render(resolve_settings({"backend": "slurm", name: value}, table("")))
        assert [ln for ln in got if ln not in base] == [f"#SBATCH {option}={value}"]
        assert [ln for ln in base if ln not in got] == []
