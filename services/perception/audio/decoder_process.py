"""pocketsphinx decoders in a process of their own, called from this one over a pipe.

pocketsphinx's Python binding keeps the interpreter lock while it decodes. In the perception
service the recognition thread held it about a third of the time, and the image side (whose
models release it) waited for it after every model call: on 2 cores its per-cycle work took
several times longer than alone. A ``DecoderHost`` runs the decoders in a child process;
``RemoteDecoder`` has the methods of ``pocketsphinx.Decoder`` that the recogniser uses, and the
calling thread waits on the pipe without the lock while the child decodes.

Audio is sent without waiting for the child's answer (``process_raw`` returns at once; the answers
are read with the next call that needs one, or when many are waiting): the recognition thread
does not wait a round trip per chunk, and the child decodes while it takes the next one.

Faults: an error inside a decoder call is raised here as ``DecoderError`` with the child's
message (for audio sent ahead: at that decoder's next call), and so is every later call of a
decoder whose child died (its utterance went with it); the recogniser replaces a decoder that
failed, and the next decoder made starts a new child.
"""

from __future__ import annotations

import logging
import signal
import socket
import subprocess
import sys
import threading
import weakref
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any, NamedTuple

log = logging.getLogger(__name__)


MAX_UNANSWERED = 64  # calls sent ahead before their answers are waited for (a few KB in the pipe)


class DecoderError(RuntimeError):
    """A decoder call failed in the decoder process (or the process ended during it)."""


class Segment(NamedTuple):
    """One word of ``seg()``: pocketsphinx's Segment fields the recogniser reads."""

    word: str
    start_frame: int
    end_frame: int
    prob: float


def _result(method: str, value: Any) -> Any:
    """A decoder method's result as plain values that cross the pipe (this file is the child's
    __main__, so its own classes would not unpickle in the parent)."""
    if method == "seg":
        return [(s.word, int(s.start_frame), int(s.end_frame), float(s.prob)) for s in value or ()]
    return value


def _serve(conn: Any) -> None:
    """The child: decoders by number, each call answered ``(True, value)`` or ``(False, message)``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the parent, which closes the pipe
    import pocketsphinx

    decoders: dict[int, Any] = {}
    while True:
        try:
            ident, method, args = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            return
        try:
            if method == "__new__":
                decoders[ident] = pocketsphinx.Decoder(**args[0])
                value = None
            elif method == "__del__":
                for i in args[0]:
                    decoders.pop(i, None)
                value = None
            else:
                value = _result(method, getattr(decoders[ident], method)(*args))
            conn.send((True, value))
        except Exception as exc:
            conn.send((False, f"{type(exc).__name__}: {exc}"))


class DecoderHost:
    """The decoder process: started on first use, again after it died; ``close`` ends it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._conn: Any = None
        self._proc: Any = None
        self.generation = 0  # children started so far
        self._next = 0
        self._dead: list[int] = []  # decoders collected here, to drop in the child (list.append is atomic)
        self._unanswered: list[int] = []  # decoders of calls sent ahead, oldest first
        self._failed: dict[int, str] = {}  # a call sent ahead failed: raised at that decoder's next call

    def decoder(self, **options: Any) -> RemoteDecoder:
        return RemoteDecoder(self, options)

    def _start(self) -> None:
        # this file run as a script: the child imports nothing of the service (a forked copy
        # would carry the model threads; multiprocessing's spawn would run the service's main)
        ours, theirs = socket.socketpair()
        with theirs:
            self._proc = subprocess.Popen(
                [sys.executable, str(Path(__file__)), str(theirs.fileno())],
                pass_fds=[theirs.fileno()],
                stdin=subprocess.DEVNULL,
            )
        self._conn = Connection(ours.detach())
        self.generation += 1
        self._dead.clear()
        self._unanswered.clear()
        self._failed.clear()
        if self.generation > 1:
            log.warning("the speech decoder process ended: started again")

    def new_id(self, options: dict[str, Any]) -> tuple[int, int]:
        """Make a decoder in the child: (its number, the child's generation)."""
        with self._lock:
            if not self.alive():
                self._stop()
                self._start()
            self._next += 1
            self._exchange(self._next, "__new__", (options,))
            return self._next, self.generation

    def call(self, ident: int, method: str, args: tuple[Any, ...], answer: bool = True) -> Any:
        """``method`` of decoder ``ident`` in the child; without ``answer`` it is only sent (its
        answer is read later; a failure is raised at the decoder's next call)."""
        with self._lock:
            if ident in self._failed:
                raise DecoderError(self._failed.pop(ident))
            if self._dead:
                dead, self._dead = self._dead, []
                for i in dead:
                    self._failed.pop(i, None)
                self._exchange(0, "__del__", (dead,))
            if answer:
                return self._exchange(ident, method, args)
            self._send(ident, method, args)
            self._unanswered.append(ident)
            self._collect(keep=MAX_UNANSWERED)
            return None

    def _send(self, ident: int, method: str, args: tuple[Any, ...]) -> None:
        if self._conn is None:
            raise DecoderError("the speech decoder process has ended")
        try:
            self._conn.send((ident, method, args))
        except OSError as exc:
            self._stop()
            raise DecoderError(f"the speech decoder process ended ({type(exc).__name__})") from None

    def _receive(self) -> tuple[bool, Any]:
        try:
            return self._conn.recv()
        except (EOFError, OSError) as exc:
            self._stop()
            raise DecoderError(f"the speech decoder process ended ({type(exc).__name__})") from None

    def _collect(self, keep: int = 0) -> None:
        """Read the answers of the calls sent ahead that are in, and wait for more while more
        than ``keep`` are outstanding."""
        while self._unanswered and (len(self._unanswered) > keep or self._conn.poll(0)):
            ok, value = self._receive()
            ident = self._unanswered.pop(0)
            if not ok:
                self._failed.setdefault(ident, value)

    def forget(self, ident: int, generation: int) -> None:
        if generation == self.generation:
            self._dead.append(ident)

    def _exchange(self, ident: int, method: str, args: tuple[Any, ...]) -> Any:
        """One call and its answer (the lock held), after the answers of the calls sent ahead: a
        child that does not answer is left for the next call to replace."""
        self._send(ident, method, args)
        self._collect()
        ok, value = self._receive()
        if not ok:
            raise DecoderError(value)
        if ident in self._failed:  # a call sent ahead failed: so does this one's decoder
            raise DecoderError(self._failed.pop(ident))
        return value

    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def _stop(self) -> None:
        if self._conn is not None:
            self._conn.close()
        if self._proc is not None:
            try:
                self._proc.wait(timeout=2)  # it ends at the pipe's end of file
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(timeout=2)
        self._conn = self._proc = None

    def close(self) -> None:
        with self._lock:
            self._stop()


class RemoteDecoder:
    """A pocketsphinx decoder living in ``host``'s process: the methods a recognition stream calls
    (lookups and batch decoding stay on the recogniser's decoder in the service)."""

    def __init__(self, host: DecoderHost, options: dict[str, Any]):
        self._host = host
        self._ident, self._generation = host.new_id(options)
        weakref.finalize(self, host.forget, self._ident, self._generation)

    def _call(self, method: str, *args: Any, answer: bool = True) -> Any:
        if self._generation != self._host.generation or not self._host.alive():
            raise DecoderError("the speech decoder process ended: this decoder went with it")
        return self._host.call(self._ident, method, args, answer)

    def start_utt(self) -> None:
        self._call("start_utt")

    def end_utt(self) -> None:
        self._call("end_utt")

    def process_raw(self, data: bytes, no_search: bool = False, full_utt: bool = False) -> None:
        """Sent to be decoded; it returns at once (pocketsphinx's frame count is not waited for)."""
        self._call("process_raw", data, no_search, full_utt, answer=False)

    def set_cmn(self, cmn: str) -> None:
        self._call("set_cmn", cmn)

    def get_cmn(self) -> str:
        return self._call("get_cmn")

    def seg(self) -> list[Segment]:
        return [Segment(*s) for s in self._call("seg")]


if __name__ == "__main__":
    _serve(Connection(int(sys.argv[1])))
