"""Shared fixtures: an in-process Zenoh router on a free port, and client nodes on it."""

from __future__ import annotations

import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager

import pytest

from common.bus import Node, free_local_endpoint, open_node, open_session
from common.config import BusConfig
from common.errors import ConfigError


def start_router(robot: str = "head"):
    """An in-process router session on a free loopback port: (session, endpoint)."""
    for _ in range(5):  # the port may be taken between the probe and the bind
        endpoint = free_local_endpoint()
        try:
            return open_session(BusConfig(robot=robot, mode="router", listen=[endpoint], connect=[])), endpoint
        except ConfigError:
            continue
    raise RuntimeError("no free port for a Zenoh router")


@pytest.fixture
def free_endpoint() -> Callable[[], str]:
    """Factory of loopback TCP endpoints on free ports."""
    return free_local_endpoint


@contextmanager
def running_router() -> Iterator[str]:
    """An ``rgs router`` running as its own process on a free port (stopped with SIGTERM): its endpoint."""
    endpoint = free_local_endpoint()
    with tempfile.TemporaryFile("w+") as errors:  # a file, not a pipe: a long-lived router's log never blocks it
        proc = subprocess.Popen(
            [sys.executable, "-m", "services", "router", "--listen", endpoint],
            stdout=subprocess.PIPE,
            stderr=errors,
            text=True,
        )
        line = proc.stdout.readline() if proc.stdout else ""
        if "listening on" not in line:
            proc.kill()
            proc.wait()
            errors.seek(0)
            raise RuntimeError(f"rgs router did not start: {line!r} {errors.read()}")
        yield endpoint
        proc.terminate()
        if proc.wait(timeout=10) != 0:
            errors.seek(0)
            raise RuntimeError(f"rgs router exited with {proc.returncode} on SIGTERM: {errors.read()[-2000:]}")


@pytest.fixture
def router_process() -> Iterator[str]:
    """Endpoint of an ``rgs router`` process of the test's own."""
    with running_router() as endpoint:
        yield endpoint


@pytest.fixture(scope="module")
def module_router_process() -> Iterator[str]:
    """Endpoint of an ``rgs router`` process shared by a module's cases."""
    with running_router() as endpoint:
        yield endpoint


@pytest.fixture
def zenoh_router() -> Iterator[str]:
    """Endpoint of a fresh in-process Zenoh router (never a fixed port)."""
    session, endpoint = start_router()
    yield endpoint
    session.close()


@pytest.fixture
def bus_config(zenoh_router: str) -> BusConfig:
    """Client BusConfig connected to the test router."""
    return BusConfig(connect=[zenoh_router])


@pytest.fixture
def make_node(bus_config: BusConfig) -> Iterator[Callable[[str], Node]]:
    """Factory of client nodes on the test router, closed at the end of the test."""
    with ExitStack() as stack:
        yield lambda service: stack.enter_context(open_node(bus_config, service))
