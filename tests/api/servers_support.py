"""Real Redis and PostgreSQL servers for the tests (imported as ``servers_support``).

Each server runs from its Debian package's binaries (``redis-server``; ``initdb`` and
``pg_ctl`` of the ``postgresql`` package, under ``/usr/lib/postgresql/<major>/bin``),
on a free loopback port, with its files in a temporary directory removed when it
stops. ``make test`` installs both packages when they are missing
(``scripts/test-servers.sh``); without them a test that needs one fails with a line
saying so, it is not skipped.

PostgreSQL refuses to run as root (``initdb`` and ``postgres`` exit at once), so as
root the cluster is created and run as the package's ``postgres`` system user
(``runuser``), in a directory that user owns; as any other user it runs as that user.
Authentication is ``trust`` on loopback only, the superuser named ``cgahand``.
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
import time
import uuid
from pathlib import Path

__all__ = ["PostgresServer", "RedisServer", "missing_servers"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _postgres_bin() -> Path | None:
    """The newest installed PostgreSQL's bin directory, or None."""
    majors = [Path(p).parent for p in glob.glob("/usr/lib/postgresql/*/bin/initdb")]
    majors = [p for p in majors if p.parent.name.isdigit()]
    if majors:
        return max(majors, key=lambda p: int(p.parent.name))
    initdb = shutil.which("initdb")
    return Path(initdb).parent if initdb else None


def missing_servers() -> list[str]:
    """The Debian packages whose server binaries are not installed."""
    missing = []
    if shutil.which("redis-server") is None:
        missing.append("redis-server")
    if _postgres_bin() is None:
        missing.append("postgresql")
    return missing


def _wait_port(port: int, proc: subprocess.Popen | None, what: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"{what} exited with {proc.returncode} before it listened")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"{what} did not listen on port {port} within {timeout} s")


class RedisServer:
    """A ``redis-server`` on a free loopback port, its append-only file in ``directory``.

    :meth:`restart` stops it (SIGTERM: it finishes writing its append-only file) and
    starts it again on the same port and directory, as a restarted Redis would come back.
    ``appendfsync``: ``always`` (the tests: every write on disk before its reply, so
    that even a SIGKILL loses nothing) or ``everysec`` (production's usual, the bench).
    """

    def __init__(self, appendfsync: str = "always") -> None:
        self.appendfsync = appendfsync
        binary = shutil.which("redis-server")
        if binary is None:
            raise RuntimeError("redis-server is not installed (make test installs it)")
        self.binary = binary
        self.directory = Path(tempfile.mkdtemp(prefix="cgahand-redis-"))
        self.port = _free_port()
        self.proc: subprocess.Popen | None = None
        self.start()

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [
                self.binary,
                "--port", str(self.port),
                "--bind", "127.0.0.1",
                "--dir", str(self.directory),
                "--appendonly", "yes",
                "--appendfsync", self.appendfsync,
                "--save", "",
                "--daemonize", "no",
                "--logfile", str(self.directory / "redis.log"),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )  # fmt: skip
        _wait_port(self.port, self.proc, "redis-server", 15.0)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self.proc = None

    def restart(self) -> None:
        self.stop()
        self.start()

    def close(self) -> None:
        self.stop()
        shutil.rmtree(self.directory, ignore_errors=True)


class PostgresServer:
    """A PostgreSQL cluster made by ``initdb`` in a temporary directory, run by ``pg_ctl``
    on a free loopback port (its socket in the same directory). :meth:`new_database`
    makes an empty database for one test and returns its ``postgresql://`` URL."""

    user = "cgahand"

    def __init__(self) -> None:
        bindir = _postgres_bin()
        if bindir is None:
            raise RuntimeError("PostgreSQL is not installed (make test installs it)")
        self.bindir = bindir
        self.run_as = "postgres" if os.geteuid() == 0 else None
        self.directory = Path(tempfile.mkdtemp(prefix="cgahand-postgres-"))
        self.data = self.directory / "data"
        self.port = _free_port()
        if self.run_as is not None:
            shutil.chown(self.directory, self.run_as, self.run_as)
        self._run(
            "initdb", "-D", str(self.data), "-U", self.user, "-A", "trust",
            "-E", "UTF8", "--locale=C", "--no-sync",
        )  # fmt: skip
        self.start()

    def start(self) -> None:
        options = (
            f"-p {self.port} -c listen_addresses=127.0.0.1 "
            f"-c unix_socket_directories={self.directory} -c fsync=off "
            "-c synchronous_commit=off -c full_page_writes=off -c max_connections=100"
        )
        self._run(
            "pg_ctl", "-D", str(self.data), "-o", options, "-l", str(self.directory / "log"),
            "-w", "-t", "60", "start",
        )  # fmt: skip
        _wait_port(self.port, None, "postgres", 30.0)

    def stop(self) -> None:
        """Stop the server (its connections are closed); :meth:`start` brings it back."""
        self._run("pg_ctl", "-D", str(self.data), "-m", "fast", "-w", "stop")

    def _run(self, tool: str, *args: str) -> None:
        command = [str(self.bindir / tool), *args]
        if self.run_as is not None:
            command = ["runuser", "-u", self.run_as, "--", *command]
        done = subprocess.run(command, capture_output=True, text=True, cwd=self.directory)
        if done.returncode != 0:
            raise RuntimeError(f"{tool} failed ({done.returncode}): {done.stderr or done.stdout}")

    def url(self, database: str = "postgres") -> str:
        return f"postgresql://{self.user}@127.0.0.1:{self.port}/{database}"

    def new_database(self) -> str:
        import psycopg

        name = "t_" + uuid.uuid4().hex[:12]
        with psycopg.connect(self.url(), autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def close(self) -> None:
        try:
            self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop")
        finally:
            shutil.rmtree(self.directory, ignore_errors=True)
