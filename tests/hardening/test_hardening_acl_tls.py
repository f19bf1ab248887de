"""Mutual TLS and access control together, started the way deploy/board.sh starts them.

deploy/make-test-certs.sh writes a test CA, the router's and the clients' certificates into
deploy/zenoh/certs of a folder laid out as the repository; ``rgs router`` runs
deploy/zenoh/tls-router.example.json5 there with board.sh's two listen endpoints (tcp on
loopback for the board, tls for the PC).
"""

from __future__ import annotations

import importlib.util
import json
import re
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from common.bus import free_local_endpoint
from common.config import TlsConfig
from common.errors import ConfigError

_spec = importlib.util.spec_from_file_location("acl_helpers", Path(__file__).with_name("test_hardening_acl.py"))
A = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(A)

DEPLOY = A.REPO / "deploy"
TLS_CONFIG = DEPLOY / "zenoh" / "tls-router.example.json5"
pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl")


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("certs")
    subprocess.run(
        ["bash", str(DEPLOY / "make-test-certs.sh"), str(folder), "pc", "viewer"],
        check=True,
        capture_output=True,
        timeout=60,
    )
    return folder


@pytest.fixture
def tls_board(tmp_path, certs) -> Iterator[tuple[str, str, Path]]:
    A.write_credentials(tmp_path)
    shutil.copytree(certs, tmp_path / "deploy" / "zenoh" / "certs")
    tcp = free_local_endpoint()
    tls = free_local_endpoint().replace("tcp/", "tls/")
    proc = A.start_router(tmp_path, TLS_CONFIG, [tcp, tls])
    yield tcp, tls, tmp_path
    A.stop_router(proc)


def tls_session(endpoint: str, folder: Path, user: str, ca: str = "ca.pem") -> zenoh.Session:
    certs = folder / "deploy" / "zenoh" / "certs"
    tls = TlsConfig(
        root_ca_certificate=str(certs / ca),
        certificate=str(certs / f"{user}.pem"),
        private_key=str(certs / f"{user}.key"),
        enable_mtls=True,
    )
    return A.session(endpoint, folder, user, tls=tls)


def test_make_test_certs_writes_v3_certificates_with_the_dialled_address(certs):
    for name in ("ca", "router", "pc", "viewer"):
        assert (certs / f"{name}.pem").exists()
    text = subprocess.run(
        ["openssl", "x509", "-in", str(certs / "router.pem"), "-noout", "-text"], capture_output=True, text=True
    ).stdout
    assert "Version: 3" in text and "IP Address:127.0.0.1" in text
    verify = subprocess.run(
        ["openssl", "verify", "-CAfile", str(certs / "ca.pem"), str(certs / "router.pem"), str(certs / "pc.pem")],
        capture_output=True,
        text=True,
    )
    assert verify.returncode == 0, verify.stderr


def test_access_control_holds_over_tls(tls_board):
    tcp, tls, folder = tls_board
    receivers = A.Receivers(tcp, folder)  # the board's services on loopback tcp
    viewer = tls_session(tls, folder, "viewer")
    pc = tls_session(tls, folder, "pc")
    try:
        for expr in A.COVERING + A.TARGET_COVERING:
            viewer.put(expr, f"viewer {expr}".encode(), **A.QOS)
        A.flushed(viewer)
        for key in (A.KEYS.shift, A.KEYS.estop, A.KEYS.target):
            pc.put(key, f"marker tls {key}".encode(), **A.QOS)
        assert A.collect(receivers, "tls") == []  # the pc's commands over TLS arrive, nothing else
    finally:
        for s in (viewer, pc):
            s.close()
        receivers.close()


def test_tls_endpoint_refuses_plain_and_unknown_ca_clients(tls_board, tmp_path_factory):
    _, tls, folder = tls_board
    with pytest.raises(ConfigError, match="cannot open"):
        A.session(tls, folder, "pc")  # no TLS at all
    other = tmp_path_factory.mktemp("other-ca")
    subprocess.run(["bash", str(DEPLOY / "make-test-certs.sh"), str(other), "pc"], check=True, capture_output=True)
    shutil.copy(other / "ca.pem", folder / "deploy" / "zenoh" / "certs" / "other-ca.pem")
    with pytest.raises(ConfigError, match="cannot open"):
        tls_session(tls, folder, "pc", ca="other-ca.pem")


def test_tls_config_keeps_the_board_access_control():
    board = zenoh.Config.from_file(str(DEPLOY / "zenoh" / "board-router.json5"))
    tls = zenoh.Config.from_file(str(TLS_CONFIG))
    for path in ("access_control", "transport/auth/usrpwd/dictionary_file"):
        assert tls.get_json(path) == board.get_json(path)


def test_board_sh_names_every_endpoint_of_the_tls_router():
    """--listen replaces the file's list: board.sh's TLS branch must listen on tcp and tls and
    use the TLS config; its services dial loopback tcp."""
    script = (DEPLOY / "board.sh").read_text()
    branch = script[script.index('RGS_BOARD_TLS:-0}" = 1') : script.index("else")]
    assert "tls-router.example.json5" in branch
    listens = re.findall(r"--listen (\S+)", branch)
    assert {ep.split("/")[0] for ep in listens} == {"tcp", "tls"}
    assert "--connect tcp/127.0.0.1:7447" in branch
    file_listen = json.loads(zenoh.Config.from_file(str(TLS_CONFIG)).get_json("listen/endpoints"))
    assert sorted(listens) == sorted(file_listen)
