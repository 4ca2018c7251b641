"""The worker protocol on a real pipe: typed requests answered by type, parts of a
streaming answer, failures as themselves, large bytes beside the pickle."""

from __future__ import annotations

import multiprocessing
import pickle
import threading
from dataclasses import dataclass

import numpy as np
import pytest

from api.workers.protocol import (
    OUT_OF_BAND_BYTES,
    Answer,
    Failed,
    Handler,
    Part,
    Ping,
    Request,
    Stop,
    message_frames,
    out_of_band,
    receive_message,
    send_message,
    serve,
)
from service.errors import InvalidInput


@dataclass(frozen=True)
class Echo(Request[bytes]):
    data: bytes
    label: str = ""


@dataclass(frozen=True)
class Count(Request[int]):
    up_to: int


@dataclass(frozen=True)
class Refuse(Request[None]):
    why: str


class _Handler(Handler):
    def __init__(self) -> None:
        super().__init__({Echo: self.echo, Count: self.count, Refuse: self.refuse})

    def echo(self, request: Echo, emit) -> bytes:
        return request.data

    def count(self, request: Count, emit) -> int:
        for i in range(request.up_to):
            emit(i)
        return request.up_to

    def refuse(self, request: Refuse, emit) -> None:
        raise InvalidInput(request.why)


def test_a_handler_answers_by_the_requests_type():
    handler = _Handler()
    assert handler(Echo(b"abc")) == b"abc"
    parts = []
    assert handler(Count(3), parts.append) == 3 and parts == [0, 1, 2]
    with pytest.raises(RuntimeError, match="does not stream"):
        handler(Count(1))
    with pytest.raises(InvalidInput, match=r"expected a request of Count, Echo, Refuse, got Ping"):
        handler(Ping())


def test_large_bytes_travel_beside_the_pickle():
    rng = np.random.default_rng(7)
    data = rng.bytes(OUT_OF_BAND_BYTES + 1)
    request = out_of_band(Echo(data, "big"))
    frames = message_frames(request)
    assert len(frames) == 2 and len(frames[0]) < 1000  # the bytes are the second frame
    assert out_of_band(Echo(b"small")) == Echo(b"small")  # small ones stay in the pickle
    assert len(message_frames(out_of_band(Echo(b"small")))) == 1
    received = _through_a_pipe(request)
    assert type(received.data) is bytes and received == Echo(data, "big")
    array = rng.normal(size=(300, 100))  # numpy arrays go out of band by themselves
    assert len(message_frames(Answer(array))) == 2
    assert np.array_equal(_through_a_pipe(Answer(array)).value, array)


def _through_a_pipe(message):
    """``message`` sent on a pipe (from a thread: it is larger than the pipe's buffer)
    and received at its other end."""
    a, b = multiprocessing.Pipe()
    sender = threading.Thread(target=send_message, args=(a, message))
    sender.start()
    received = receive_message(b)
    sender.join(timeout=10)
    return received


def test_serve_answers_each_request_in_order_until_stop():
    api, child = multiprocessing.Pipe()
    worker = threading.Thread(target=serve, args=(child, _Handler()), daemon=True)
    worker.start()
    assert isinstance(receive_message(api), Answer)  # ready: the child's pid
    requests = [Ping(), Echo(b"x"), Count(2), Refuse("no such thing"), Ping()]
    for request in requests:
        send_message(api, request)
    replies = [receive_message(api) for _ in range(6)]
    assert replies[:4] == [Answer(None), Answer(b"x"), Part(0), Part(1)]
    assert replies[4] == Answer(2)
    failed = replies[5]
    assert isinstance(failed, Failed) and isinstance(failed.error, InvalidInput)
    assert str(failed.error) == "no such thing"
    assert receive_message(api) == Answer(None)
    send_message(api, Stop())
    worker.join(timeout=10)
    assert not worker.is_alive()


def test_a_bug_in_a_handler_comes_back_as_a_runtime_error(caplog):
    class Buggy(Handler):
        def __init__(self) -> None:
            super().__init__({Echo: lambda request, emit: 1 / 0})

    api, child = multiprocessing.Pipe()
    worker = threading.Thread(target=serve, args=(child, Buggy()), daemon=True)
    worker.start()
    receive_message(api)
    send_message(api, Echo(b""))
    reply = receive_message(api)
    assert isinstance(reply, Failed) and isinstance(reply.error, RuntimeError)
    assert "ZeroDivisionError" in str(reply.error)
    send_message(api, Stop())
    worker.join(timeout=10)
    pickle.dumps(reply)  # what a worker sends pickles
