"""The tests' S3 server (tests/s3_server.py) is a real one: it keeps what is written, refuses
requests signed with other keys, and honours conditional writes (the lease relies on them)."""

from __future__ import annotations

import os

import pytest


def _store(server, bucket: str, secret: str | None = None):
    from obstore.store import S3Store

    return S3Store(
        bucket,
        endpoint=server.endpoint,
        access_key_id=server.access_key,
        secret_access_key=secret if secret is not None else server.secret_key,
        region="us-east-1",
        client_options={"allow_http": True},
    )


def test_the_server_keeps_objects_and_refuses_other_keys(s3_server, s3_bucket) -> None:
    import obstore
    from obstore.exceptions import PermissionDeniedError

    assert os.environ["AWS_ENDPOINT_URL"] == s3_server.endpoint
    assert s3_server.endpoint.startswith("http://127.0.0.1:")
    good = _store(s3_server, s3_bucket)
    obstore.put(good, "a/b.bin", b"hello")
    assert bytes(obstore.get(good, "a/b.bin").bytes()) == b"hello"
    wrong = _store(s3_server, s3_bucket, secret="not-the-secret")
    with pytest.raises(PermissionDeniedError):  # 403 SignatureDoesNotMatch
        obstore.get(wrong, "a/b.bin")
    with pytest.raises(FileNotFoundError):
        obstore.get(_store(s3_server, s3_bucket + "-missing"), "a/b.bin")


def test_the_server_honours_if_none_match_and_if_match(s3_server, s3_bucket) -> None:
    import obstore
    from obstore.exceptions import AlreadyExistsError, PreconditionError

    store = _store(s3_server, s3_bucket)
    obstore.put(store, "lease.json", b"first", mode="create")
    with pytest.raises(AlreadyExistsError):  # If-None-Match: *
        obstore.put(store, "lease.json", b"second", mode="create")
    tag = obstore.head(store, "lease.json")["e_tag"]
    obstore.put(store, "lease.json", b"third", mode={"e_tag": tag})  # If-Match
    with pytest.raises(PreconditionError):  # the tag is no longer the object's
        obstore.put(store, "lease.json", b"fourth", mode={"e_tag": tag})
    assert bytes(obstore.get(store, "lease.json").bytes()) == b"third"


def _listening(pid: int) -> set[tuple[str, int]]:
    """The (address, port) of every TCP socket process ``pid`` listens on (from /proc)."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as fh:
            for line in list(fh)[1:]:
                cols = line.split()
                if cols[3] == "0A" and cols[9] in inodes:  # LISTEN
                    addr, port = cols[1].split(":")
                    ip = ".".join(str(int(addr[i : i + 2], 16)) for i in (6, 4, 2, 0))
                    found.add((ip if len(addr) == 8 else addr, int(port, 16)))
    return found


def test_every_port_the_server_opens_is_its_own_on_loopback(s3_server) -> None:
    listening = _listening(s3_server.process.pid)
    assert {port for _, port in listening} == set(s3_server.ports.values())
    assert {ip for ip, _ in listening} == {"127.0.0.1"}
