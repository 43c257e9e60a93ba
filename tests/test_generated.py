"""generated/: deterministic, headed, checked for staleness, and refused when edited."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from derive.export.export import HEADER

ROOT = Path(__file__).resolve().parent.parent
GENERATED = ROOT / "generated"
FUNCTIONS = (
    "kinematics",
    "wheel_speeds",
    "mass_matrix",
    "reduced_dynamics",
    "forward_dynamics",
    "constraint",
)


#: What derive.wheels.export writes for every wheel-list robot (a car adds car_control, ...).
WHEEL_FUNCTIONS = (
    "kinematics",
    "wheel_rates",
    "reduced_dynamics",
    "forward_dynamics",
    "state_rate",
)


def _digest(files: dict[str, str]) -> str:
    return hashlib.sha256(json.dumps(files, sort_keys=True).encode()).hexdigest()


# --------------------------------------------------------------------------------------
# Determinism
# --------------------------------------------------------------------------------------
DIGEST_CODE = (
    "import hashlib, json; from derive.pipeline.main import build_tree; "
    "print(hashlib.sha256(json.dumps(build_tree(), sort_keys=True).encode()).hexdigest())"
)
EDITED, STRAY, REMOVED = "mass_matrix.casadi", "stray.casadi", "wheel_speeds.casadi"


def _edit_copy(folder: Path) -> None:
    """One edited, one extra and one missing file."""
    target = folder / EDITED
    target.write_text(target.read_text().replace("instructions", "instruction", 1))
    (folder / STRAY).write_text("# not generated\n")
    (folder / REMOVED).unlink()


@pytest.fixture(scope="module")
def builds(tmp_path_factory) -> SimpleNamespace:
    """Three builds at once, as one build takes seconds: build_tree() in this process;
    build_tree() in another process with another str-hash seed; and
    `python -m derive --check --out COPY` on an edited copy of generated/."""
    from derive.pipeline.main import build_tree

    edited = tmp_path_factory.mktemp("edited") / "generated"
    shutil.copytree(GENERATED, edited, ignore=shutil.ignore_patterns("__pycache__"))
    _edit_copy(edited)
    before = {str(p.relative_to(edited)): p.read_bytes() for p in edited.rglob("*") if p.is_file()}
    seed = "4242" if os.environ.get("PYTHONHASHSEED") != "4242" else "17"
    pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE, "text": True, "cwd": ROOT}
    other = subprocess.Popen(
        [sys.executable, "-c", DIGEST_CODE], env={**os.environ, "PYTHONHASHSEED": seed}, **pipes
    )
    check = subprocess.Popen(
        [sys.executable, "-m", "derive", "--check", "--out", str(edited)], **pipes
    )
    try:
        tree = build_tree()
        other_out, other_err = other.communicate(timeout=300)
        check_out, check_err = check.communicate(timeout=300)
    finally:
        other.kill()
        check.kill()
    assert other.returncode == 0, other_err
    return SimpleNamespace(
        tree=tree,
        other_digest=other_out.strip(),
        check_rc=check.returncode,
        check_out=check_out,
        check_err=check_err,
        edited=edited,
        edited_before=before,
    )


@pytest.mark.slow
def test_build_tree_is_deterministic(builds):
    """Two builds (two processes, two hash seeds, no shared caches) give the same files."""
    assert builds.other_digest == _digest(builds.tree)
    assert set(FUNCTIONS) <= {Path(k).stem for k in builds.tree if k.endswith(".casadi")}
    assert {"manifest.json", "claims.json", "__init__.py"} <= set(builds.tree)


# --------------------------------------------------------------------------------------
# Headers
# --------------------------------------------------------------------------------------
def _generated_files() -> list[Path]:
    return sorted(p for p in GENERATED.rglob("*") if p.is_file() and "__pycache__" not in p.parts)


def _check_header(name: str, text: str) -> None:
    if name.endswith((".py", ".casadi")):
        assert text.startswith(f"# {HEADER}\n"), name
    elif name.endswith(".json"):
        assert json.loads(text)["header"] == HEADER, name
    elif name.endswith((".md", ".c", ".h")):
        assert HEADER in "\n".join(text.splitlines()[:3]), name
    else:
        pytest.fail(f"unexpected generated file type: {name}")


def _robot_folders() -> list[Path]:
    """generated/ (the paper's robot) and generated/robots/NAME/ (the other built-ins)."""
    return [GENERATED, *sorted(p.parent for p in GENERATED.glob("robots/*/manifest.json"))]


def test_every_generated_file_has_the_header():
    files = _generated_files()
    listed = set()
    folders = _robot_folders()
    assert len(folders) >= 2  # the paper's robot and at least one other built-in
    for folder in folders:
        man = json.loads((folder / "manifest.json").read_text())
        rel = set(map(str, {e["file"] for e in man["functions"].values()} | set(man["files"])))
        prefix = "" if folder == GENERATED else str(folder.relative_to(GENERATED)) + "/"
        listed |= {prefix + r for r in rel | {"manifest.json"}}
    assert {str(p.relative_to(GENERATED)) for p in files} == listed
    for path in files:
        _check_header(path.name, path.read_text())
    assert "do not edit" in HEADER and "python -m derive" in HEADER


def test_header_check_can_fail():
    with pytest.raises(AssertionError):
        _check_header("x.casadi", "jhpnnag...\n")
    with pytest.raises(AssertionError):
        _check_header("x.c", "int main;\n" * 5 + f"/* {HEADER} */\n")
    with pytest.raises(KeyError):
        _check_header("x.json", "{}")


@pytest.mark.slow
def test_header_of_in_memory_tree(builds):
    """The files build_tree() would write carry the header too (not only the checked-in ones)."""
    for rel, text in builds.tree.items():
        _check_header(rel, text)


# --------------------------------------------------------------------------------------
# Staleness check
# --------------------------------------------------------------------------------------
@pytest.mark.slow
def test_check_fails_on_edited_copy(builds):
    assert builds.check_rc != 0
    problems = [ln.strip() for ln in builds.check_err.splitlines() if ln.startswith("  ")]
    # exactly the three edits: every other file of that build is byte-identical to generated/
    assert sorted(problems) == sorted(
        [f"stale:   {EDITED}", f"extra:   {STRAY}", f"missing: {REMOVED}"]
    ), builds.check_err
    assert "python -m derive" in builds.check_err
    # --check writes nothing
    after = {
        str(p.relative_to(builds.edited)): p.read_bytes()
        for p in builds.edited.rglob("*")
        if p.is_file()
    }
    assert after == builds.edited_before


@pytest.mark.slow
def test_check_passes_on_unedited_copy(builds, generated_copy, monkeypatch, capsys):
    """main --check on an unedited copy exits 0 (the build reused from the fixture)."""
    import derive.pipeline.main

    monkeypatch.setattr(derive.pipeline.main, "build_tree", lambda **kwargs: builds.tree)
    before = {p: p.read_bytes() for p in generated_copy.rglob("*") if p.is_file()}
    assert derive.pipeline.main.main(["--check", "--out", str(generated_copy)]) == 0
    assert "up to date" in capsys.readouterr().out
    _edit_copy(generated_copy)
    assert derive.pipeline.main.main(["--check", "--out", str(generated_copy)]) == 1
    assert f"stale:   {EDITED}" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in before if p.exists()} != before


def test_diff_tree_detects_one_byte(tmp_path):
    from derive.export.export import write_tree
    from derive.pipeline.main import diff_tree

    files = {str(p.relative_to(GENERATED)): p.read_text() for p in _generated_files()}
    write_tree(tmp_path, files)
    assert diff_tree(files, tmp_path) == []
    path = tmp_path / "claims.json"
    path.write_bytes(path.read_bytes() + b" ")
    assert diff_tree(files, tmp_path) == ["stale:   claims.json"]
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "x.pyc").write_bytes(b"")
    assert diff_tree(files, tmp_path) == [
        "stale:   claims.json"
    ]  # caches are not files of the tree


def test_regenerated_is_the_written_and_read_back_tree(tmp_path, monkeypatch):
    """--check compares the tree as written and read back: in memory where that round trip
    is the identity (generated/ itself, a plain text), through a folder otherwise (a
    carriage return read back as a newline; a file where another one's folder goes)."""
    from derive.export.export import write_tree
    from derive.pipeline.main import regenerated

    def through_folder(files):
        out = tmp_path / f"t{len(list(tmp_path.iterdir()))}"
        write_tree(out, files)
        return {str(p.relative_to(out)): p.read_text() for p in out.rglob("*") if p.is_file()}

    files = {str(p.relative_to(GENERATED)): p.read_text() for p in _generated_files()}
    files["robots/x/a.txt"] = "é\n"
    assert regenerated(files) == through_folder(files) == files
    crlf = {"a/b.txt": "one\r\ntwo\rthree\n"}
    assert regenerated(crlf) == through_folder(crlf) == {"a/b.txt": "one\ntwo\nthree\n"}
    with pytest.raises(OSError):
        regenerated({"a": "1", "a/b": "2"})


# --------------------------------------------------------------------------------------
# The loader refuses edited files
# --------------------------------------------------------------------------------------
@pytest.fixture
def loader(generated_copy, fresh_load_caches, monkeypatch):
    monkeypatch.setattr(fresh_load_caches, "generated_dir", lambda: generated_copy)
    return fresh_load_caches


def _rewrite_manifest(folder: Path, change) -> None:
    path = folder / "manifest.json"
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")


def test_load_from_copy_works(loader, generated_copy):
    fn = loader.load("forward_dynamics")
    assert fn.name() == "forward_dynamics"
    assert loader.generated_dir() == generated_copy


def test_load_refuses_edited_file(loader, generated_copy):
    path = generated_copy / "forward_dynamics.casadi"
    lines = path.read_text().splitlines(keepends=True)
    payload = lines[-1]
    lines[-1] = payload[:100] + ("a" if payload[100] != "a" else "b") + payload[101:]
    path.write_text("".join(lines))
    with pytest.raises(loader.GeneratedFileError) as info:
        loader.load("forward_dynamics")
    msg = str(info.value)
    # the copy is no checkout (no derive/ beside it): the installed wheel's command
    assert (
        "forward_dynamics.casadi" in msg and "regenerate with: wmr-sym derive (or reinstall" in msg
    )
    # only the edited file is refused
    assert loader.load("kinematics").name() == "kinematics"


def test_load_refuses_other_casadi_version(loader, generated_copy):
    import casadi as ca

    major, minor = (int(t) for t in ca.__version__.split(".")[:2])
    other = f"{major}.{minor + 1}.0"
    _rewrite_manifest(generated_copy, lambda doc: doc.update(casadi=other))
    with pytest.raises(loader.GeneratedFileError) as info:
        loader.load("mass_matrix")
    assert other in str(info.value) and "wmr-sym derive" in str(info.value)


def test_remedy_in_a_checkout_names_the_checkout(loader, generated_copy):
    """Beside a derive/ package (a checkout), the remedy is the checkout's command."""
    (generated_copy.parent / "derive").mkdir()
    (generated_copy.parent / "derive" / "__main__.py").write_text("")
    (generated_copy / "kinematics.casadi").write_text("# edited\n")
    with pytest.raises(loader.GeneratedFileError) as info:
        loader.load("kinematics")
    assert "regenerate with: wmr-sym derive (from the checkout" in str(info.value)


def test_the_installed_command_writes_where_load_reads():
    """Installed, derive is wmr_sym._derive and writes to wmr_sym/generated: the folder the
    runtime reads (the package-dir mapping puts derive/ and generated/ side by side)."""
    import tomllib

    import derive.pipeline.main

    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert cfg["package-dir"] == {"wmr_sym.generated": "generated", "wmr_sym._derive": "derive"}
    assert "derive" not in cfg["packages"] and "wmr_sym._derive" in cfg["packages"]
    assert (
        derive.pipeline.main.GENERATED
        == Path(derive.__file__).resolve().parent.parent / "generated"
    )
    # every layer folder of derive/ ships (a subpackage missing here would be left out of the
    # wheel, and an installed wmr-sym verify would fail on its first import of it)
    folders = sorted(
        "wmr_sym._derive." + ".".join(p.parent.relative_to(ROOT / "derive").parts)
        for p in (ROOT / "derive").rglob("__init__.py")
        if p.parent != ROOT / "derive" and "__pycache__" not in p.parts
    )
    assert folders, "derive/ has no layer folders"
    missing = [f for f in folders if f not in cfg["packages"]]
    assert missing == [], f"not in [tool.setuptools] packages: {missing}"


def test_load_accepts_other_patch_version(loader, generated_copy):
    import casadi as ca

    major, minor = ca.__version__.split(".")[:2]
    _rewrite_manifest(generated_copy, lambda doc: doc.update(casadi=f"{major}.{minor}.99"))
    assert loader.load("mass_matrix").n_in() == 2


def test_load_refuses_missing_and_unreadable(loader, generated_copy):
    (generated_copy / "constraint.casadi").unlink()
    with pytest.raises(loader.GeneratedFileError, match="constraint.casadi"):
        loader.load("constraint")
    # a corrupt payload whose hash was updated too: CasADi cannot read it
    path = generated_copy / "wheel_speeds.casadi"
    header = "".join(ln for ln in path.read_text().splitlines(keepends=True) if ln.startswith("#"))
    text = header + "notacasadiserialization\n"
    path.write_text(text)
    sha = hashlib.sha256(text.encode()).hexdigest()
    _rewrite_manifest(
        generated_copy, lambda doc: doc["functions"]["wheel_speeds"].update(sha256=sha)
    )
    loader.manifest.cache_clear()  # the manifest is read once per process
    with pytest.raises(loader.GeneratedFileError, match="cannot read .*wheel_speeds.casadi"):
        loader.load("wheel_speeds")
    with pytest.raises(KeyError, match="no generated function"):
        loader.load("no_such_function")


def test_load_refuses_missing_manifest(loader, generated_copy):
    (generated_copy / "manifest.json").unlink()
    with pytest.raises(loader.GeneratedFileError, match="manifest.json"):
        loader.load("kinematics")


@pytest.mark.parametrize("folder", _robot_folders(), ids=lambda p: p.name)
def test_manifest_hashes_match_files(folder):
    man = json.loads((folder / "manifest.json").read_text())
    wheel_list = "wheel_list" in man["robot"]  # derive.wheels: its own functions
    assert set(WHEEL_FUNCTIONS if wheel_list else FUNCTIONS) <= set(man["functions"])
    for entry in man["functions"].values():
        text = (folder / entry["file"]).read_text()
        assert hashlib.sha256(text.encode()).hexdigest() == entry["sha256"]
    for rel, sha in man["files"].items():
        assert hashlib.sha256((folder / rel).read_text().encode()).hexdigest() == sha


# --------------------------------------------------------------------------------------
# The runtime does not need SymPy
# --------------------------------------------------------------------------------------
def test_runtime_does_not_import_sympy(python, tmp_path):
    code = (
        "import sys, wmr_sym\n"
        "for n in wmr_sym.names(): wmr_sym.load(n)\n"
        "print(wmr_sym.load('forward_dynamics')([0, 0, 0.3], [1, 0.2], [0.1, 0.1], "
        "[2.3, 0.28, 0.1, 0.04, 0.02, 0.01, 0.0021]))\n"
        "print('SYMPY' if 'sympy' in sys.modules else 'NOSYMPY')\n"
        "print('DERIVE' if 'derive' in sys.modules else 'NODERIVE')\n"
    )
    out = python("-c", code, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.split()
    assert "NOSYMPY" in lines and "NODERIVE" in lines
