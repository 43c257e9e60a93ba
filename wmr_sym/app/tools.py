"""The tool layer: the only place wmr_sym reaches for the derive package (and SymPy).

``wmr-sym verify`` (the claims report, --claims, --objects, --symbols, --mutations) needs
the symbolic derivation at run time. Installed from the wheel, derive is the package
``wmr_sym._derive``; in a source checkout that is not installed, it is the top-level
``derive``. ``import wmr_sym``, ``load`` and
``simulate`` never come here.
"""

from __future__ import annotations

import importlib
import sys
from types import ModuleType


def derive_package() -> str:
    """The name to run derive by: ``wmr_sym._derive`` (installed) or ``derive`` (a checkout).

    Importing either makes ``derive`` importable in this process (the installed package
    registers itself under that name). ImportError when neither is there.
    """
    try:
        importlib.import_module("wmr_sym._derive")
        return "wmr_sym._derive"
    except ImportError:
        importlib.import_module("derive")
        return "derive"


def derive_module(name: str) -> ModuleType:
    """A module of the derive package, e.g. ``derive_module("pipeline.main")``."""
    derive_package()
    return importlib.import_module(f"derive.{name}")


def derive_command() -> list[str]:
    """The command that regenerates the functions: ``python -m <derive package>``."""
    return [sys.executable, "-m", derive_package()]


def import_urdf(path, **options):
    """derive's URDF importer (:func:`derive.model.urdf.import_urdf`; numpy only, no SymPy):
    (robot file TOML text, report). A bad URDF raises ``derive.model.urdf.UrdfError``."""
    return derive_module("model.urdf").import_urdf(path, **options)


def urdf_error() -> type[ValueError]:
    """The importer's one-line error class, ``derive.model.urdf.UrdfError``."""
    return derive_module("model.urdf").UrdfError


def robot_folder(robot_file: str) -> str:
    """The folder of a robot file's generated functions, derived on first use into the
    derive cache (``$XDG_CACHE_HOME/wmr-sym/robots/KEY``, keyed by the robot's content and
    the derive sources, as :mod:`derive.pipeline.cache`): what ``--robot FILE.toml`` runs on.
    A bad robot file raises ``derive.model.robot.RobotFileError`` (one line), before the
    "deriving ..." line is printed."""
    import os
    import shutil

    cache, main = derive_module("pipeline.cache"), derive_module("pipeline.main")
    wheel_list = _wheel_list(robot_file)
    if wheel_list is not None:  # a [[wheel]] list (derive.wheels): keyed by its document
        import json

        doc = json.dumps(wheel_list, sort_keys=True)
        name = cache.key("wheels", str(robot_file), doc, str(main.SEED))
    else:
        name = main.robot_key(robot_file, main.SEED, False)
    folder = cache.cache_dir().parent / "robots" / name
    if (folder / "manifest.json").is_file():
        return str(folder)
    if wheel_list is not None:  # a bad list is refused (one line) before the line below
        derive_module("wheels.spec").read_wheeled(robot_file)
    else:
        derive_module("model.robot").robot(
            robot_file
        )  # a bad file is refused before the line below
    print(f"wmr-sym: deriving {robot_file} (cached for later runs) ...", file=sys.stderr)
    files = (
        main.robot_tree(robot_file)
        if wheel_list is not None
        else main.cached_robot_tree(robot_file)
    )
    tmp = folder.with_name(f".{name}.{os.getpid()}.tmp")  # one per process: no clash
    derive_module("export.export").write_tree(tmp, files)
    try:
        tmp.replace(folder)  # whole folders appear at once: a reader never sees half a robot
    except OSError:  # another process put the same robot there first: keep its folder
        if not (folder / "manifest.json").is_file():
            raise
        shutil.rmtree(tmp, ignore_errors=True)
    return str(folder)


def _wheel_list(robot_file: str) -> dict | None:
    """The robot file's document when it lists its wheels (``[[wheel]]``), else None (a
    two-wheel file, or one the two-wheel reader reports on)."""
    spec = derive_module("wheels.spec")
    try:
        doc = spec.document(robot_file)
    except Exception:  # unreadable: derive.model.robot says why, as before
        return None
    return doc if spec.is_wheel_list(doc) else None


def robot_file_error() -> type[ValueError]:
    """derive's one-line robot-file error class, ``derive.model.robot.RobotFileError``."""
    return derive_module("model.robot").RobotFileError


def urdf_robot_file(urdf: str) -> tuple[str, object]:
    """(robot file, import report) of a URDF: imported by :func:`import_urdf` (defaults:
    the platform both wheels hang from, no options) and written once into the cache
    (``$XDG_CACHE_HOME/wmr-sym/urdf/NAME-KEY.toml``, keyed by the URDF's bytes and the
    importer's source), so ``--robot FILE.urdf`` derives and runs it like a robot file.
    A bad URDF raises ``derive.model.urdf.UrdfError`` (one line)."""
    import hashlib
    import os
    from pathlib import Path

    path = Path(urdf).expanduser()
    if not path.is_file():
        raise urdf_error()(f"{urdf}: no such URDF file")
    module = derive_module("model.urdf")
    text, report = module.import_urdf(path)
    digest = hashlib.sha256(path.read_bytes())
    digest.update(Path(module.__file__).read_bytes())
    folder = derive_module("pipeline.cache").cache_dir().parent / "urdf"
    out = folder / f"{path.stem}-{digest.hexdigest()[:16]}.toml"
    if not out.is_file() or out.read_text(encoding="utf-8") != text:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(out)
    return str(out), report
