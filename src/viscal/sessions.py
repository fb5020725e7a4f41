"""Session labels of calibration samples: which samples share one target and camera mount.

A *session* is a stretch of capture in which the mounts did not change (one grasp of the
fixture, one taping of the board, one day). A calibration set may label each sample with
its session in the optional ``session`` column (docs/calibration-set.md, *Sessions*), so
that calibration can give each session its own mount while all share the robot's
parameters. This module holds the label rules and helpers; :mod:`viscal.dataset` reads,
writes and re-exports them.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import PurePath

import numpy as np

from viscal.errors import DataError

SESSION_COLUMN = "session"  # optional column; written after `source` when a set has labels
SESSION_CHARS = "A-Za-z0-9_.:-"
SESSION_MAX = 64  # characters in a label
DEFAULT_SESSION = "default"  # the one session of a set without labels (session_labels)

_LABEL = re.compile(f"[{SESSION_CHARS}]{{1,{SESSION_MAX}}}\\Z")
_NOT_LABEL_CHAR = re.compile(f"[^{SESSION_CHARS}]")


def session_labels(cs) -> tuple[list[str], np.ndarray]:
    """The distinct session labels of the set ``cs`` in order of first appearance, and for
    each sample the index (N,) int64 of its label in that list.

    A set without session labels is one session: ``([DEFAULT_SESSION], zeros(N))``
    (check ``cs.sessions is None`` to tell it from a set that has labels)."""
    if cs.sessions is None:
        return [DEFAULT_SESSION], np.zeros(len(cs), dtype=np.int64)
    labels, first, inverse = np.unique(np.asarray(cs.sessions).astype(str),
                                       return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")          # appearance rank -> sorted position
    rank = np.empty(len(order), dtype=np.int64)
    rank[order] = np.arange(len(order))
    return [str(labels[k]) for k in order], rank[inverse.reshape(-1)]


def check_session_label(label, what: str = "session label", path=None) -> str:
    """``label`` if it is a valid session label, else a DataError naming ``what``: 1 to
    SESSION_MAX characters of ``A-Z a-z 0-9 _ . : -``."""
    if not isinstance(label, str) or not _LABEL.match(label):
        raise DataError(f"{what} {label!r} must be 1 to {SESSION_MAX} characters of "
                        f"{SESSION_CHARS}", path=path, column=SESSION_COLUMN)
    return label


def check_labels(labels, path, lines=None, offset: int = 0) -> None:
    """Every label is valid; the first bad one is a DataError naming its file line
    (``lines[i]``) or its sample index (``offset + i``). Each distinct label is checked
    once, so a long set of a few sessions costs one pass of hashing."""
    bad = {x for x in set(labels) if not isinstance(x, str) or not _LABEL.match(x)}
    if not bad:
        return
    i = next(i for i, x in enumerate(labels) if x in bad)
    message = (f"session label {labels[i]!r} must be 1 to {SESSION_MAX} characters of "
               f"{SESSION_CHARS}")
    if lines is None:
        raise DataError(f"sample {offset + i}: {message}", path=path, column=SESSION_COLUMN)
    raise DataError(message, path=path, line=int(lines[i]), column=SESSION_COLUMN)


def label_array(sessions, n: int) -> np.ndarray:
    """Labels as an (N,) object array of str (object, so that assigning a longer label
    never truncates); a single str is repeated for all ``n`` samples."""
    if isinstance(sessions, str):
        return np.full(n, sessions, dtype=object)
    out = np.empty(len(sessions), dtype=object)
    out[:] = list(sessions)
    return out


def utc_session_label(when: float | None = None) -> str:
    """The default label of a capture run: its start time (``when``, s since the epoch;
    default now) in UTC as ``YYYYmmddTHHMMSSZ``."""
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime(time.time() if when is None else when))


def file_session_label(path) -> str:
    """A session label made from a file name: its stem with every character that a label
    may not hold replaced by ``_``, cut to SESSION_MAX; ``set`` without a name."""
    stem = PurePath(os.fspath(path)).stem if path else ""
    return _NOT_LABEL_CHAR.sub("_", stem)[:SESSION_MAX] or "set"


def concat_labels(sets, file_sessions: bool = False) -> np.ndarray | None:
    """The labels of the concatenation of ``sets``: a set without labels gets one for all
    its rows from its file name, made unique (``-2``, ``-3``, ...) against every other
    label; None when no set has labels and ``file_sessions`` is False."""
    if not file_sessions and all(cs.sessions is None for cs in sets):
        return None
    used = {str(x) for cs in sets if cs.sessions is not None for x in cs.sessions}
    parts = []
    for cs in sets:
        if cs.sessions is not None:
            parts.append(np.asarray(cs.sessions, dtype=object))
            continue
        base = file_session_label(cs.path)
        label, k = base, 2
        while label in used:
            suffix = f"-{k}"
            label, k = base[:SESSION_MAX - len(suffix)] + suffix, k + 1
        used.add(label)
        parts.append(np.full(len(cs), label, dtype=object))
    return np.concatenate(parts).astype(object) if parts else None
