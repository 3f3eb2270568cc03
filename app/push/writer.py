"""The push threads of an API process: the messages the event loop has read, stored in
batches (``app.push.service.push_batch``), each answered once its batch is committed.

Phones push at once, so messages wait while one is stored: a push thread takes every
message waiting when it is free (up to :data:`MAX_BATCH`) into one transaction, one
``BEGIN`` and one ``COMMIT`` for all, and hands each message's answer back to the loop that
waits for it. Under a light load a batch is one message; under a heavy one the commit, and
the switches between the loop and the thread, are shared by many. Nothing is kept in the
process: a message is answered only once it is in the database, and one whose batch never
committed (the process killed) was never answered, so the phone's next message goes on as
if it had been lost."""

from __future__ import annotations

import asyncio
import logging
import queue
import threading
import weakref

import orjson

from app.core.errors import ServiceError
from app.push import service
from app.trips.transport import decode_transfer

log = logging.getLogger(__name__)

#: Threads that store push messages at once in each API process, by database, unless
#: PAVETRACE_PUSH_THREADS says: the work is mostly Python (one thread at a time under the
#: GIL) and SQLite writes one transaction at a time, so that more threads there only wait on
#: each other (the pool, the write lock, the GIL). On PostgreSQL a thread also waits on the
#: network for each statement, which others use.
PUSH_THREADS = {"sqlite": 1, "postgresql": 4}
#: The most messages one transaction stores: on SQLite it holds the write lock meanwhile
#: (about 0.3 ms a message), which the worker's writes wait for.
MAX_BATCH = 64


class PushWriter:
    """The push threads of one runtime, fed by :meth:`store`; :meth:`stop` ends them."""

    def __init__(self, runtime) -> None:
        self.runtime = runtime
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        threads = runtime.settings.push_threads or PUSH_THREADS.get(
            runtime.engine.dialect.name, 1)
        self._threads = [threading.Thread(target=self._run, name=f"pavetrace-push-{i}",
                                          daemon=True) for i in range(threads)]
        for thread in self._threads:
            thread.start()

    async def store(self, secret: str, body: bytes, content_encoding: str | None) -> bytes:
        """The message stored; its answer's JSON once committed (its error raised)."""
        loop = asyncio.get_running_loop()
        future = loop.create_future()
        self.queue.put((secret, body, content_encoding, loop, future))
        return await future

    def stop(self) -> None:
        for _ in self._threads:
            self.queue.put(None)

    def _run(self) -> None:
        while True:
            first = self.queue.get()
            if first is None:
                return
            batch = [first]
            while len(batch) < MAX_BATCH:
                try:
                    item = self.queue.get_nowait()
                except queue.Empty:
                    break
                if item is None:  # stop once this batch is done
                    self.queue.put(None)
                    break
                batch.append(item)
            try:
                answers = self._store(batch)
            except Exception as exc:  # a bug: every message of the batch is answered 500
                log.exception("a batch of %d push messages failed", len(batch))
                answers = [exc] * len(batch)
            for (*_, loop, future), answer in zip(batch, answers, strict=True):
                try:
                    loop.call_soon_threadsafe(_settle, future, answer)
                except RuntimeError:  # the loop is closed: nobody waits for this answer
                    pass

    def _store(self, batch: list) -> list[bytes | Exception]:
        settings = self.runtime.settings
        answers: list[bytes | Exception | None] = [None] * len(batch)
        bodies: list[tuple[int, str, bytes]] = []
        for i, (secret, body, encoding, _loop, _future) in enumerate(batch):
            try:
                bodies.append((i, secret, decode_transfer(
                    body, encoding, settings, limit=settings.push_max_message_bytes)))
            except ServiceError as exc:
                answers[i] = exc
        stored = service.push_batch(
            engine=self.runtime.engine, session_factory=self.runtime.session_factory,
            messages=[(secret, data) for _i, secret, data in bodies])
        for (i, _secret, _data), answer in zip(bodies, stored, strict=True):
            answers[i] = answer if isinstance(answer, Exception) else orjson.dumps(
                answer.model_dump())
        return answers


def _settle(future: asyncio.Future, answer: bytes | Exception) -> None:
    if future.cancelled():
        return
    if isinstance(answer, Exception):
        future.set_exception(answer)
    else:
        future.set_result(answer)


_writers: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_lock = threading.Lock()


def writer_of(runtime) -> PushWriter:
    """The push threads of this runtime's database, started at its first message."""
    engine = runtime.engine
    writer = _writers.get(engine)
    if writer is None:
        with _lock:
            writer = _writers.get(engine)
            if writer is None:
                writer = _writers[engine] = PushWriter(runtime)
    return writer


def stop_writer(runtime) -> None:
    """End the push threads of this runtime (the app's shutdown), once their batches are
    done."""
    writer = _writers.pop(runtime.engine, None)
    if writer is not None:
        writer.stop()
