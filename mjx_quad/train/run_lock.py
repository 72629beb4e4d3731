"""One process per output directory: an OS lock on DIR/.lock, held for the holder's whole life.

    with run_lock.hold(run_dir, say=print):   # train.py on RUN, eval.py on its --out
      ...

`hold` takes `fcntl.flock(LOCK_EX | LOCK_NB)` on DIR/.lock and writes one JSON line into it:
the holder's pid, host, what it is ('train', 'eval') and when it started. A second process on the
same directory is refused at once (RunLocked: one line naming the holder's pid and host). The
kernel drops a flock when its process dies, however it dies (kill -9 included), so a lock file
left by a dead process is free: the next holder takes it over and says whose it was (and that
the process is gone, when it ran on this host). A clean release empties the record; the file
stays (removing it would let a third process lock a new inode while a second holds the old one),
except in a directory that `acquire` made and nothing else was written into (a run refused before
it wrote anything), which goes with its lock file.

Holding is re-entrant within a process (train.py holds RUN for its whole life, including the
runner, which holds it too for callers that use it directly). flock is advisory and, on network
file systems, only as good as the server's locking.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
import threading
import time
from typing import Callable, Dict, Iterator, Optional

LOCK_NAME = ".lock"

_held: Dict[str, list] = {}  # realpath of the lock file -> [fd, depth, the directory if acquire made it]
_mutex = threading.Lock()


class RunLocked(RuntimeError):
  """The directory is held by another process."""


def lock_path(directory: str) -> str:
  return os.path.join(directory, LOCK_NAME)


def read_holder(path: str) -> Optional[dict]:
  """The holder record in lock file `path` (None if empty, missing or unreadable)."""
  try:
    with open(path) as f:
      rec = json.loads(f.read() or "null")
  except (OSError, ValueError):
    return None
  return rec if isinstance(rec, dict) else None


def pid_alive(pid: int) -> bool:
  try:
    os.kill(pid, 0)
  except ProcessLookupError:
    return False
  except PermissionError:  # exists, owned by someone else
    return True
  return True


def _describe(rec: Optional[dict]) -> str:
  if not rec:
    return "an unknown process (its lock file names no holder yet)"
  return f"pid {rec.get('pid')} on host {rec.get('host')!r} ({rec.get('what', '?')}, since {rec.get('since', '?')})"


def _refusal(directory: str, path: str, what: str) -> RunLocked:
  rec = None
  for _ in range(20):  # the holder writes its record right after locking: wait for it briefly
    rec = read_holder(path)
    if rec:
      break
    time.sleep(0.02)
  gone = ""
  if rec and rec.get("host") == socket.gethostname() and isinstance(rec.get("pid"), int) \
      and not pid_alive(rec["pid"]):
    gone = " (that pid is gone: a child process it started may still hold the lock)"
  return RunLocked(f"{directory!r} is in use by {_describe(rec)}{gone}; one {what} process per "
                   f"directory: wait for it, stop it, or choose another directory")


def acquire(directory: str, what: str, say: Callable[[str], None] = print) -> str:
  """Locks `directory` (created if missing) for this process; returns the lock file's path.
  Raises RunLocked (one line) when another process holds it."""
  path = lock_path(directory)
  with _mutex:
    key = os.path.realpath(path)
    if key in _held:
      _held[key][1] += 1
      return path
    created = not os.path.isdir(directory)
    os.makedirs(directory, exist_ok=True)
    key = os.path.realpath(path)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
      fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
      os.close(fd)
      if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
        raise _refusal(directory, path, what) from None
      raise
    try:
      prev = read_holder(path)
      rec = {"pid": os.getpid(), "host": socket.gethostname(), "what": what,
             "since": time.strftime("%Y-%m-%dT%H:%M:%S")}
      os.ftruncate(fd, 0)
      os.pwrite(fd, (json.dumps(rec) + "\n").encode(), 0)
      os.fsync(fd)
    except BaseException:
      os.close(fd)  # closing drops the flock
      raise
    _held[key] = [fd, 1, created and os.path.realpath(directory)]
  if prev and prev.get("pid") != os.getpid():
    state = ""
    if prev.get("host") == socket.gethostname() and isinstance(prev.get("pid"), int):
      state = ", which is gone" if not pid_alive(prev["pid"]) else ", which no longer holds it"
    say(f"  took over the stale lock {path} of {_describe(prev)}{state}")
  return path


def release(directory: str) -> None:
  """Drops one hold of `directory` taken by `acquire` (the lock itself with the last one)."""
  key = os.path.realpath(lock_path(directory))
  with _mutex:
    entry = _held.get(key)
    if entry is None:
      return
    entry[1] -= 1
    if entry[1] > 0:
      return
    del _held[key]
    made = entry[2]
    if made and os.listdir(made) == [LOCK_NAME]:  # a directory this process made and left empty
      os.unlink(key)  # (a run refused before it wrote anything leaves no directory behind)
      os.close(entry[0])
      os.rmdir(made)
      return
    os.close(entry[0])
    _clear_record(key)


def _clear_record(path: str) -> None:
  """Empties the record after a clean release (the file stays), so that the next holder reports a
  takeover only for locks left by processes that died holding them. Done without the lock held:
  a new holder that raced in first has written its own record, which is then left alone."""
  try:
    fd = os.open(path, os.O_RDWR)
  except OSError:
    return
  try:
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
  except OSError:
    os.close(fd)
    return
  try:
    rec = read_holder(path)
    if rec and rec.get("pid") == os.getpid():
      os.ftruncate(fd, 0)
  finally:
    os.close(fd)


@contextlib.contextmanager
def hold(directory: str, what: str, say: Callable[[str], None] = print) -> Iterator[str]:
  """`acquire` for the duration of a with block."""
  path = acquire(directory, what, say)
  try:
    yield path
  finally:
    release(directory)


def run_holding(main: Callable[[object, list], int], argv=None) -> int:
  """main(argv, held) -> exit code, every directory whose lock it appended to `held` released
  when it returns or raises (the CLIs' main: they lock their output directory before jax loads)."""
  held: list = []
  try:
    return main(argv, held)
  finally:
    for d in held:
      release(d)
