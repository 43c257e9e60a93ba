"""A content-addressed cache of what derive computes: a claims report, a robot's files.

An entry's key is a SHA-256 of everything its content depends on: every source and data file
of the derive package (so any edit of the derivation, a claims file or a robot file it ships
invalidates every entry), the versions of Python, SymPy, CasADi and NumPy, and the request
itself (the claims files' bytes, the robot's document, the seed). Nothing is keyed by time
or path, so a warm run gives what a cold run gives, byte for byte.

Entries are JSON text (never pickles: reading one runs no code) in
``$XDG_CACHE_HOME/wmr-sym/derive`` (else ``~/.cache/wmr-sym/derive``). Each entry stores the
SHA-256 of its payload; it is written to a temporary file and renamed into place, so a
reader never sees half an entry. An entry that fails its check (truncated, edited, not
JSON) is deleted with one warning on stderr and rebuilt. A cache folder that cannot be
written only costs speed: the result is computed and returned as without a cache.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import sys
import tempfile
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

#: Bump when the entry layout changes.
FORMAT = 1
PACKAGE = Path(__file__).resolve().parents[1]  # derive/, above this layer folder


def cache_dir() -> Path:
    """``$XDG_CACHE_HOME/wmr-sym/derive``, else ``~/.cache/wmr-sym/derive`` (not created)."""
    root = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(root) / "wmr-sym" / "derive"


def _versions() -> str:
    from importlib.metadata import version

    libs = " ".join(f"{n} {version(n)}" for n in ("sympy", "casadi", "numpy"))
    return f"python {platform.python_version()} {libs}"


@cache
def source_digest() -> str:
    """SHA-256 of the derive package's sources and data (every .py and .toml, by relative
    path) and of the library versions: what every entry depends on."""
    h = hashlib.sha256(f"format {FORMAT} {_versions()}\n".encode())
    files = sorted(p for p in PACKAGE.rglob("*") if p.suffix in (".py", ".toml") and p.is_file())
    for p in files:
        rel = p.relative_to(PACKAGE).as_posix()
        if "__pycache__" in rel:
            continue
        h.update(f"{rel}\n".encode())
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def key(kind: str, *parts: str | bytes) -> str:
    """The entry name for ``kind`` (e.g. ``"verify"``) and the request's parts."""
    h = hashlib.sha256(f"{kind}\n{source_digest()}\n".encode())
    for part in parts:
        data = part.encode() if isinstance(part, str) else part
        h.update(hashlib.sha256(data).digest())
    return f"{kind}-{h.hexdigest()[:40]}"


def _warn(text: str) -> None:
    print(f"wmr-sym: {text}", file=sys.stderr)


def load(name: str) -> Any | None:
    """The payload of entry ``name``, or None when absent or corrupt (a corrupt entry is
    deleted, with one warning)."""
    path = cache_dir() / f"{name}.json"
    try:
        raw = path.read_bytes()
    except OSError:
        return None
    try:
        doc = json.loads(raw)
        text = doc["payload"]
        if doc.get("format") != FORMAT or doc.get("key") != name:
            raise ValueError("wrong format or key")
        if hashlib.sha256(text.encode()).hexdigest() != doc["sha256"]:
            raise ValueError("checksum mismatch")
        return json.loads(text)
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        _warn(f"cache entry {path} is corrupt ({exc}); deleted, recomputing")
        path.unlink(missing_ok=True)
        return None


def store(name: str, payload: Any) -> None:
    """Write entry ``name`` atomically (temporary file + rename); an unwritable cache is
    skipped silently, as the result does not depend on it."""
    folder = cache_dir()
    text = json.dumps(payload)
    doc = {
        "format": FORMAT,
        "key": name,
        "sha256": hashlib.sha256(text.encode()).hexdigest(),
        "payload": text,
    }
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.", suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            json.dump(doc, fh)
        os.replace(tmp, folder / f"{name}.json")
    except OSError:
        try:
            os.unlink(tmp)  # type: ignore[possibly-undefined]
        except (OSError, NameError):
            pass


def cached(name: str, compute: Callable[[], Any], enabled: bool = True) -> Any:
    """``compute()``'s JSON-able result, from the cache when ``enabled`` and present."""
    if not enabled:
        return json.loads(json.dumps(compute()))
    hit = load(name)
    if hit is not None:
        return hit
    value = json.loads(json.dumps(compute()))  # what a warm run returns: JSON's types
    store(name, value)
    return value
