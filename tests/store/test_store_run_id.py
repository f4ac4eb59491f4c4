"""A run made by other physics is never reused: the run id carries a digest of the engine's and the scene
builder's sources, so an edit to a law gives new run ids (and the old finished runs are not handed back)."""

from __future__ import annotations

import shutil
from pathlib import Path

from vppsim import __version__, sources
from vppsim.pipeline import run_identifier
from vppsim.spec.load import load_spec, spec_hash
from vppsim.store.runs import run_id

QUICK_STUDY = Path(__file__).resolve().parents[2] / "studies" / "quick.yaml"


def copy_of_the_package(target: Path) -> Path:
    """The physics subpackages of the installed vppsim, copied under ``target`` (a package root)."""
    for package in sources.PHYSICS_PACKAGES:
        shutil.copytree(sources.PACKAGE_ROOT / package, target / package,
                        ignore=shutil.ignore_patterns("__pycache__"))
    return target


def test_the_run_id_names_the_physics_sources():
    spec = load_spec(QUICK_STUDY)
    assert run_identifier(spec) == run_id(spec_hash(spec), "numba", f"{__version__}+{sources.PHYSICS_DIGEST}")
    assert run_identifier(spec) != run_id(spec_hash(spec), "numba", __version__)


def test_an_edit_to_a_law_gives_a_new_run_id(tmp_path):
    spec = load_spec(QUICK_STUDY)
    package = copy_of_the_package(tmp_path / "vppsim")
    assert sources.physics_digest(package) == sources.PHYSICS_DIGEST  # the copy is the installed physics
    law = package / "engine" / "numba" / "laws.py"
    law.write_text(law.read_text().replace("0.5", "0.50000001", 1))
    edited = sources.physics_digest(package)
    assert edited != sources.PHYSICS_DIGEST
    assert run_id(spec_hash(spec), "numba", f"{__version__}+{edited}") != run_identifier(spec)


def test_an_edit_to_the_scene_builder_gives_a_new_digest_and_one_elsewhere_does_not(tmp_path):
    package = copy_of_the_package(tmp_path / "vppsim")
    (package / "report").mkdir()
    (package / "report" / "figures.py").write_text("# a plot's colour changed\n")
    assert sources.physics_digest(package) == sources.PHYSICS_DIGEST
    builder = package / "scene" / "build.py"
    builder.write_text(builder.read_text() + "\n")
    assert sources.physics_digest(package) != sources.PHYSICS_DIGEST
