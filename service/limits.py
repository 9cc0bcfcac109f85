"""Request limits: the body-size middleware and the compute-time deadline."""

from __future__ import annotations

import concurrent.futures
import os
import threading
import time
from collections.abc import Callable
from functools import lru_cache
from typing import TypeVar

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.problems import ComputeTimeLimitError, problem_response

T = TypeVar("T")


class BodyLimitMiddleware:
    """Answer 413 (problem+json) to any request whose body exceeds `max_bytes`.

    The body is read here (checked against `Content-Length` first, then counted as it streams)
    and replayed to the app, so the app never sees a partial body.
    """

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = _content_length(scope)
        if declared is not None and declared > self.max_bytes:
            await self._reject(scope, receive, send)
            return
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                # client went away: let the app see the disconnect
                await self.app(scope, _replay([message], receive), send)
                return
            body = message.get("body", b"")
            size += len(body)
            if size > self.max_bytes:
                await self._reject(scope, receive, send)
                return
            chunks.append(body)
            if not message.get("more_body", False):
                break
        # One message holds the body from here on: the chunks go, and the replay hands the
        # message over (pops it) so that only the app keeps the body (memory on large programs).
        pending: list[Message] = [
            {"type": "http.request", "body": b"".join(chunks), "more_body": False}
        ]
        chunks.clear()
        await self.app(scope, _replay(pending, receive), send)

    async def _reject(self, scope: Scope, receive: Receive, send: Send) -> None:
        response = problem_response(
            413,
            "content-too-large",
            f"the request body is larger than the limit of {self.max_bytes} bytes",
            instance=scope.get("path"),
            headers={"Connection": "close"},
        )
        await response(scope, receive, send)


def _content_length(scope: Scope) -> int | None:
    for name, value in scope.get("headers", ()):
        if name == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None
    return None


def _replay(messages: list[Message], receive: Receive) -> Receive:
    pending = messages  # popped as they are handed over: nothing kept here

    async def replay() -> Message:
        if pending:
            return pending.pop(0)
        return await receive()

    return replay


class Deadline:
    """The compute-time limit of one request; `check()` raises 503 once it has passed."""

    def __init__(self, seconds: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.seconds = seconds
        self._clock = clock
        self._end = clock() + seconds
        self._expired = threading.Event()

    def remaining(self) -> float:
        return self._end - self._clock()

    def error(self) -> ComputeTimeLimitError:
        return ComputeTimeLimitError(
            f"the computation ran past the compute-time limit of {self.seconds:g} s; "
            "split the program or raise VECOMP_COMPUTE_TIME_LIMIT"
        )

    def check(self) -> None:
        if self._expired.is_set() or self._clock() > self._end:
            self._expired.set()
            raise self.error()

    def progress(self) -> Callable[[float], None]:
        """A `progress` callback for the core that stops the computation at the deadline."""

        def callback(_fraction: float) -> None:
            self.check()

        return callback

    def run(self, work: Callable[[], T]) -> T:
        """`work()` on a compute thread; 503 as soon as the deadline passes.

        A computation still running at the deadline is abandoned: the request ends with 503 at
        once, and the computation stops at its next `check()` / progress callback.
        """
        self.check()
        future = _compute_pool().submit(work)
        try:
            return future.result(timeout=max(self.remaining(), 0.0))
        except concurrent.futures.TimeoutError:
            self._expired.set()
            future.cancel()
            raise self.error() from None


@lru_cache(maxsize=1)
def _compute_pool() -> concurrent.futures.ThreadPoolExecutor:
    workers = max(2, os.cpu_count() or 1)
    return concurrent.futures.ThreadPoolExecutor(max_workers=workers, thread_name_prefix="compute")
