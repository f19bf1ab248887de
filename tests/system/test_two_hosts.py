"""The board and the PC as two hosts (two network namespaces joined by a shaped veth pair).

Needs root and iproute2; skipped with the reason otherwise. The namespaces are made and removed
here, under a fresh id per run, so parallel runs never meet."""

from __future__ import annotations

import subprocess

import pytest

from services.two_hosts import SCRIPT, TwoHosts, two_hosts_bench, unavailable

pytestmark = pytest.mark.netns


@pytest.fixture(scope="module")
def namespaces_allowed() -> None:
    reason = unavailable()
    if reason:
        pytest.skip(reason)


def _namespaces() -> set[str]:
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, check=True).stdout
    return {line.split()[0] for line in out.splitlines() if line.strip()}


def _link(ns: str, dev: str) -> str:
    return subprocess.run(["ip", "-n", ns, "-o", "link", "show", "dev", dev], capture_output=True, text=True).stdout


def _qdisc(ns: str, dev: str) -> str:
    cmd = ["ip", "netns", "exec", ns, "tc", "qdisc", "show", "dev", dev]
    return subprocess.run(cmd, capture_output=True, text=True).stdout


def test_namespaces_are_made_shaped_cut_and_removed(namespaces_allowed):
    hosts = TwoHosts()
    with hosts:
        assert {hosts.board_ns, hosts.pc_ns} <= _namespaces()
        assert "LOWER_UP" in _link(hosts.board_ns, hosts.board_if)
        hosts.shape(20)
        for ns, dev in ((hosts.board_ns, hosts.board_if), (hosts.pc_ns, hosts.pc_if)):
            assert "tbf" in _qdisc(ns, dev) and "rate 20Mbit" in _qdisc(ns, dev)
        hosts.cut()
        assert "state DOWN" in _link(hosts.pc_ns, hosts.pc_if)
        hosts.restore()
        assert "state DOWN" not in _link(hosts.pc_ns, hosts.pc_if)
        assert hosts.tx_bytes("board") >= 0
    assert not {hosts.board_ns, hosts.pc_ns} & _namespaces()


def test_namespaces_are_removed_when_the_run_fails(namespaces_allowed):
    hosts = TwoHosts()
    with pytest.raises(RuntimeError), hosts:
        raise RuntimeError("a run that fails half-way")
    assert not {hosts.board_ns, hosts.pc_ns} & _namespaces()


def test_script_refuses_bad_input_in_one_line(namespaces_allowed):
    bad = subprocess.run(["bash", str(SCRIPT), "-n", "no/slash", "up"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "id must be" in bad.stderr
    hosts = TwoHosts()
    with hosts:
        again = subprocess.run(["bash", str(SCRIPT), "-n", hosts.id, "up"], capture_output=True, text=True)
        assert again.returncode == 2 and "exists already" in again.stderr
        rate = subprocess.run(["bash", str(SCRIPT), "-n", hosts.id, "shape", "fast"], capture_output=True, text=True)
        assert rate.returncode == 2 and "Mbit/s" in rate.stderr


# --------------------------------------------------------------------------- the system across them


@pytest.fixture(scope="module")
def across(namespaces_allowed, tmp_path_factory):
    """One short run: a few cycles over a 20 Mbit/s link, the cable out 10 s, the router killed."""
    # full-size depth: perception drops the half-size depth of deploy/config/board.yaml for now
    return two_hosts_bench(
        cycles=5,
        link_mbit_s=20.0,
        cut_s=10.0,
        router_restart=True,
        out_dir=tmp_path_factory.mktemp("two-hosts"),
        depth_decimation=1,
    )


@pytest.mark.slow
def test_loop_runs_across_the_link(across):
    assert across["cycles"] == 5
    executed = across["cycles"] - across["lost_cycles"] - len(across["holds"])
    assert executed >= 1 and across["end_to_end_ms"]["n"] == executed
    # the bytes crossed the veth, and the token bucket held them to the link's rate
    assert 0 < across["board_to_pc_mbit_s"] <= across["link_mbit_s"] * 1.05


@pytest.mark.slow
def test_actuator_holds_while_the_cable_is_out_and_the_loop_resumes(across):
    cut = across["cut"]
    assert cut["shifts_on_board_during_cut"] == 0
    assert "hold" in [mode for _, mode in cut["modes_after_last_shift_s"]]
    # how fast it resumes is a figure of the bench (python -m services.two_hosts), not a test
    assert cut["resumed"], "no gaze shift executed on the board after the link came back"


@pytest.mark.slow
def test_loop_resumes_after_the_board_router_restarts(across):
    restart = across["router_restart"]
    assert restart["router_back_s"] is not None, "rgs up did not start the router again"
    assert restart["resumed"], "no gaze shift executed on the board after the router came back"
