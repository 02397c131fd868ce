"""Crash-safe, resumable appending of whole episodes to one LeRobot dataset.

Why not just `save_episode` and `finalize` at the end: LeRobot 0.6.1 bumps `meta/info.json` on
every `save_episode`, but it buffers the episode table and leaves the data parquet without a
footer until `finalize()`. A `kill -9` in between leaves a dataset that claims episodes it cannot
read. So writing goes in two steps, each with an atomic commit point:

1. journal: a finished episode (never a partial one) is written to `<root>.journal/<key>.npz`
   under a temp name and renamed. From then on nothing collected can be lost.
2. flush: journaled episodes are appended to the dataset in one LeRobot session (create or
   `resume`, `add_frame`/`save_episode` per episode, `finalize`). Before the session the dataset's
   committed state is recorded in `<root>.journal/commit.json` (its file list and copies of the few
   meta files LeRobot rewrites in place); after `finalize` a new commit record is renamed over the
   old one, and only then are the flushed journal files deleted.

On start (`open`), a dataset is rolled back to its commit record: files a session added but did
not commit are deleted (LeRobot's `resume` always starts new data/episode/video files, so a
session never modifies committed files) and the rewritten meta files are restored. Journal
entries whose key the dataset already holds are deleted, so nothing is duplicated either.

Another feature set (the few-shot BC demos of `data_tools.bc_demos`) uses the same protocol with
its own episode arrays (`arrays_type`: the journal format), feature check, frame rate and robot type.
"""

from __future__ import annotations

import base64
import contextlib
import fcntl
import json
import logging
import os
import shutil
import signal
from collections.abc import Callable
from pathlib import Path

from data_tools.schema import (
    EpisodeArrays,
    EpisodeRecord,
    SchemaError,
    atomic_write_text,
    check_features,
    read_episode_records,
    write_episode_records,
)
from ucmr_policy.constants import DATASET_FILE, EPISODES_FILE, FPS, ROBOT_TYPE

logger = logging.getLogger(__name__)

# Meta files that a LeRobot session rewrites in place (plus our own sidecars).
_SNAPSHOT_FILES = (
    "meta/info.json",
    "meta/stats.json",
    "meta/tasks.parquet",
    EPISODES_FILE,
    DATASET_FILE,
)
_SESSION_DIRS = ("data", "videos", "meta/episodes")
_STAGING_DIR = "images"  # LeRobot's per-frame PNG staging; only ever holds an unsaved episode


@contextlib.contextmanager
def scheduling_kept():
    """Restore the calling thread's (and the main thread's) CPU scheduling policy after the block.

    Run as root, the SVT-AV1 encoder behind LeRobot's default video codec switches the thread that opens
    it to real-time SCHED_FIFO 99, and every thread or process started from that thread afterwards
    inherits it: a collector or `ucmr-reproduce` that wrote a dataset then starts policy runs whose
    spinning threads starve the threads they wait for on 2 cores (measured: a run stuck for 15 min at its
    third iteration). Nothing here wants real-time scheduling, so every LeRobot write session runs in this.
    """
    threads = {0, os.getpid()} if hasattr(os, "sched_getscheduler") else set()
    saved = {t: (os.sched_getscheduler(t), os.sched_getparam(t)) for t in threads}
    try:
        yield
    finally:
        for t, (policy, param) in saved.items():
            if (os.sched_getscheduler(t), os.sched_getparam(t)) != (policy, param):
                os.sched_setscheduler(t, policy, param)


def append_episode(ds, arrays: EpisodeArrays, record) -> None:
    """Write one episode's frames into an open LeRobot dataset and number its record."""
    record.episode_index = ds.meta.total_episodes
    record.length = len(arrays)
    for frame in arrays.frames():
        ds.add_frame(frame)
    ds.save_episode()


def crash_point(name: str) -> None:
    """Test seam: `UCMR_KILL_AT=<name>[:<n>]` SIGKILLs this process the n-th time it passes `name`.

    Lets the resume tests kill a real collector at the exact moments that matter (mid-session, after
    LeRobot's finalize but before our commit, ...), not just at a random time.
    """
    spec = os.environ.get("UCMR_KILL_AT")
    if not spec:
        return
    target, _, count = spec.partition(":")
    if target != name:
        return
    _CRASH_COUNTS[name] = _CRASH_COUNTS.get(name, 0) + 1
    if _CRASH_COUNTS[name] >= int(count or 1):
        if os.environ.get("UCMR_BACKGROUND_WRITER"):  # the collector dies with its writer
            os.kill(os.getppid(), signal.SIGKILL)
        os.kill(os.getpid(), signal.SIGKILL)


_CRASH_COUNTS: dict[str, int] = {}


def journal_dir(root: Path) -> Path:
    return root.with_name(root.name + ".journal")


def _episode_file(journal: Path, key: str) -> Path:
    return journal / (key.replace("/", "__") + ".npz")


def _key_of(path: Path) -> str:
    return path.stem.replace("__", "/")


def _dataset_files(root: Path) -> dict[str, int]:
    files = {}
    for sub in _SESSION_DIRS:
        base = root / sub
        if base.exists():
            for p in base.rglob("*"):
                if p.is_file():
                    files[p.relative_to(root).as_posix()] = p.stat().st_size
    return files


class EpisodeStore:
    """Append episodes to the LeRobot dataset at `root`; see the module docstring for the protocol."""

    def __init__(
        self,
        root: str | Path,
        repo_id: str,
        features: dict,
        *,
        use_videos: bool = True,
        vcodec: str | None = None,
        arrays_type: type = EpisodeArrays,
        check_dataset: Callable[[dict], None] = check_features,
        fps: int = FPS,
        robot_type: str = ROBOT_TYPE,
    ):
        self.root = Path(root)
        self.repo_id = repo_id
        self.features = features
        self.use_videos = use_videos
        self.vcodec = vcodec
        self.arrays_type = arrays_type  # its load_npz reads the journal files
        self.check_dataset = check_dataset  # raises on an existing dataset of another schema
        self.fps = fps
        self.robot_type = robot_type
        self.journal = journal_dir(self.root)
        self._opened = False

    # ------------------------------------------------------------------ recovery
    @contextlib.contextmanager
    def _locked(self):
        """One writer at a time (flock: released by the kernel even when its holder is killed).

        A background writer orphaned by a `kill -9` of its collector finishes its session first; a
        restarted collector waits here instead of racing it.
        """
        self.journal.mkdir(parents=True, exist_ok=True)
        with open(self.journal / "lock", "w") as fh:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                logger.warning("%s is being written by another process; waiting for it", self.root)
                fcntl.flock(fh, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)

    def open(self) -> set[str]:
        """Recover from any interruption; returns the keys of every episode already kept."""
        with self._locked():
            return self._open_locked()

    def _open_locked(self) -> set[str]:
        for tmp in self.journal.glob("*.tmp"):
            tmp.unlink()  # an episode being journaled when the process died: it never happened
        commit_path = self.journal / "commit.json"
        if commit_path.exists():
            self._rollback(json.loads(commit_path.read_text()))
        else:
            self._commit()  # first start (or a finished dataset being extended): record its state
        if self.root.exists():
            from lerobot.datasets import LeRobotDatasetMetadata

            meta = LeRobotDatasetMetadata(self.repo_id, root=self.root)
            self.check_dataset(meta.features)
            _check_compatible(meta.features, self.features)
        kept = {r.key for r in read_episode_records(self.root)}
        for path in self.journal.glob("*.npz"):
            if _key_of(path) in kept:  # flushed and committed, but the process died before deleting it
                path.unlink()
        self._opened = True
        return kept | set(self.journaled_keys())

    def journaled_keys(self) -> list[str]:
        return [_key_of(p) for p in sorted(self.journal.glob("*.npz"))]

    def _snapshot(self) -> dict:
        snap = {"root_exists": self.root.exists(), "files": {}, "meta": {}, "top_level": []}
        if snap["root_exists"]:
            snap["files"] = _dataset_files(self.root)
            snap["top_level"] = sorted(p.name for p in self.root.iterdir())
            for rel in _SNAPSHOT_FILES:
                p = self.root / rel
                snap["meta"][rel] = base64.b64encode(p.read_bytes()).decode() if p.exists() else None
        return snap

    def _commit(self) -> None:
        atomic_write_text(self.journal / "commit.json", json.dumps(self._snapshot()))

    def _rollback(self, snap: dict) -> None:
        root = self.root
        if not snap["root_exists"]:
            if root.exists():
                logger.warning("removing %s: its first write session was interrupted", root)
                shutil.rmtree(root)
            return
        if not root.exists():
            raise SchemaError(
                f"{root} vanished although {self.journal} records it; move the journal away to start over"
            )
        removed = 0
        for rel in set(_dataset_files(root)) - set(snap["files"]):
            (root / rel).unlink()
            removed += 1
        missing = [rel for rel in snap["files"] if not (root / rel).exists()]
        if missing:
            raise SchemaError(f"{root} is damaged: committed files are missing: {missing[:5]}")
        keep = {"data", "videos", "meta", *snap.get("top_level", ["README.md"])} - {_STAGING_DIR}
        for entry in list(root.iterdir()):  # LeRobot's staging images/ and video temp dirs
            if entry.name not in keep:
                shutil.rmtree(entry) if entry.is_dir() else entry.unlink()
                removed += 1
        for rel, data in snap["meta"].items():
            p = root / rel
            if data is None:
                p.unlink(missing_ok=True)
            else:
                p.write_bytes(base64.b64decode(data))
        for sub in _SESSION_DIRS:
            base = root / sub
            if base.exists():
                for d in sorted((p for p in base.rglob("*") if p.is_dir()), reverse=True):
                    if not any(d.iterdir()):
                        d.rmdir()
        if removed:
            logger.warning("rolled %s back to its last commit (%d uncommitted files removed)", root, removed)

    # ------------------------------------------------------------------ writing
    def journal_episode(self, arrays: EpisodeArrays, record: EpisodeRecord) -> None:
        """Make one finished episode durable (the commit point of collection)."""
        if not self._opened:
            raise RuntimeError("call open() first")
        arrays.check(self.features)
        if not record.key:
            raise ValueError("an episode record needs a key")
        arrays.save_npz(_episode_file(self.journal, record.key), record)

    def pending(self) -> int:
        return len(list(self.journal.glob("*.npz")))

    def flush(self, order: list[str] | None = None) -> int:
        """Append every journaled episode to the dataset (in `order` of keys if given); commit."""
        with self._locked():
            return self._flush_locked(order)

    @scheduling_kept()
    def _flush_locked(self, order: list[str] | None) -> int:
        paths = sorted(self.journal.glob("*.npz"))
        if not paths:
            return 0
        if order is not None:
            rank = {k: i for i, k in enumerate(order)}
            paths.sort(key=lambda p: rank.get(_key_of(p), len(rank)))
        from lerobot.datasets import LeRobotDataset

        encoder = None
        if self.use_videos and self.vcodec:
            from lerobot.configs import RGBEncoderConfig

            encoder = RGBEncoderConfig(vcodec=self.vcodec)
        if self.root.exists():
            ds = LeRobotDataset.resume(self.repo_id, root=self.root, rgb_encoder=encoder)
        else:
            self.root.parent.mkdir(parents=True, exist_ok=True)
            ds = LeRobotDataset.create(
                self.repo_id,
                self.fps,
                self.features,
                root=self.root,
                robot_type=self.robot_type,
                use_videos=self.use_videos,
                rgb_encoder=encoder,
            )
        records = read_episode_records(self.root)
        for path in paths:
            arrays, record = self.arrays_type.load_npz(path)
            append_episode(ds, arrays, record)
            records.append(record)
            crash_point("flush_episode")
        ds.finalize()
        crash_point("flush_finalized")
        write_episode_records(self.root, records)
        self._commit()
        crash_point("flush_committed")
        for path in paths:
            path.unlink()
        return len(paths)

    def close(self) -> None:
        """Forget the journal (after a successful finalize): the dataset is its own record now."""
        if self.journal.exists() and not any(self.journal.glob("*.npz")):
            shutil.rmtree(self.journal)
        self._opened = False


def _check_compatible(have: dict, want: dict) -> None:
    problems = []
    for key, spec in want.items():
        got = have.get(key)
        if got is None:
            continue
        if got["dtype"] != spec["dtype"] or tuple(got["shape"]) != tuple(spec["shape"]):
            problems.append(
                f"{key}: dataset has {got['dtype']} {tuple(got['shape'])}, "
                f"this run wants {spec['dtype']} {tuple(spec['shape'])}"
            )
        elif (got.get("info") or {}).get("sample_rate") != (spec.get("info") or {}).get("sample_rate"):
            problems.append(
                f"{key}: wrong sample rate, dataset has {got.get('info', {}).get('sample_rate')} Hz, "
                f"this run wants {spec.get('info', {}).get('sample_rate')} Hz"
            )
    if problems:
        raise SchemaError(
            "the existing dataset was made with other settings; use another root or the "
            "same settings:\n  - " + "\n  - ".join(problems)
        )


@scheduling_kept()
def write_dataset(
    root: str | Path,
    repo_id: str,
    features: dict,
    episodes,
    *,
    use_videos: bool = True,
    vcodec: str | None = None,
) -> int:
    """One-shot write of (EpisodeArrays, EpisodeRecord) pairs into a new dataset at `root`.

    For tools that build a dataset in a temp directory and rename it into place (convert, merge):
    they need no journal, because an interrupted run leaves only the temp directory behind.
    """
    from lerobot.datasets import LeRobotDataset

    encoder = None
    if use_videos and vcodec:
        from lerobot.configs import RGBEncoderConfig

        encoder = RGBEncoderConfig(vcodec=vcodec)
    root = Path(root)
    ds = LeRobotDataset.create(
        repo_id, FPS, features, root=root, robot_type=ROBOT_TYPE, use_videos=use_videos, rgb_encoder=encoder
    )
    records = []
    try:
        for arrays, record in episodes:
            arrays.check(features)
            append_episode(ds, arrays, record)
            records.append(record)
    finally:
        ds.finalize()
    write_episode_records(root, records)
    return len(records)


class BackgroundWriter:
    """Runs `EpisodeStore.flush` in a long-lived writer process while the collector simulates.

    Simulation and LeRobot's writing (stats, video encoding, parquet) each take about one core, so
    overlapping them nearly doubles collection throughput on two cores. The protocol on disk is the
    same as for synchronous flushes (the writer takes the lock, flushes what is journaled, commits);
    the writer exits when its pipe closes, i.e. when the collector exits or is killed.
    """

    def __init__(self, store: EpisodeStore, order: list[str]):
        import multiprocessing as mp

        ctx = mp.get_context("spawn")  # no fork of a process holding an EGL context
        self._conn, child = ctx.Pipe()
        args = (child, str(store.root), store.repo_id, store.features, store.use_videos, store.vcodec, order)
        os.environ["UCMR_BACKGROUND_WRITER"] = "1"  # inherited by the spawned writer only
        try:
            self._proc = ctx.Process(target=_writer_main, args=args, daemon=True, name="ucmr-writer")
            self._proc.start()
        finally:
            os.environ.pop("UCMR_BACKGROUND_WRITER", None)
        child.close()
        self.busy = False
        self.flushed = 0

    def _result(self, block: bool) -> None:
        if not self.busy or (not block and not self._conn.poll()):
            return
        try:
            status, value = self._conn.recv()
        except EOFError:
            raise RuntimeError(
                f"the dataset writer process died (exit code {self._proc.exitcode}); rerun the same command to continue"
            ) from None
        self.busy = False
        if status != "ok":
            raise RuntimeError(f"the dataset writer failed:\n{value}")
        self.flushed += value

    def request_flush(self) -> bool:
        """Start a flush unless one is running; True if started."""
        self._result(block=False)
        if self.busy:
            return False
        self._conn.send("flush")
        self.busy = True
        return True

    def drain(self) -> None:
        """Wait for the running flush, then flush whatever is still journaled."""
        self._result(block=True)
        self.request_flush()
        self._result(block=True)

    def close(self) -> None:
        with contextlib.suppress(BrokenPipeError, OSError):
            self._conn.send("exit")
        self._conn.close()
        self._proc.join(timeout=60)


def _writer_main(conn, root, repo_id, features, use_videos, vcodec, order) -> None:
    import traceback

    from data_tools import quiet_third_party

    quiet_third_party()
    store = EpisodeStore(root, repo_id, features, use_videos=use_videos, vcodec=vcodec)
    store._opened = True
    while True:
        try:
            msg = conn.recv()
        except EOFError:  # the collector is gone
            return
        if msg == "exit":
            return
        try:
            conn.send(("ok", store.flush(order)))
        except Exception:  # reported to the collector, which raises it
            conn.send(("error", traceback.format_exc()))
