"""The committed pins: every dependency of pyproject.toml is pinned in .ci/constraints.txt (a
new dependency without `.ci/lock` would install unpinned in CI), and the lowest-versions run
uses exactly pyproject's lower bounds of numpy and scipy."""

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).parents[1]
NAME = re.compile(r"^([A-Za-z0-9_.-]+)(?:\[[^\]]*\])?\s*(.*)$")


def _normal(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _requirements() -> dict[str, str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    lines = list(project["dependencies"])
    for extra in ("test", "bench", "dev"):
        lines += project["optional-dependencies"][extra]
    out = {}
    for line in lines:
        match = NAME.match(line)
        assert match, line
        out[_normal(match.group(1))] = match.group(2)
    return out


def _pins(path: Path) -> dict[str, list[str]]:
    pins: dict[str, list[str]] = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if "==" in line:
            name, version = line.split("==", 1)
            pins.setdefault(_normal(name), []).append(version.split(";")[0].strip())
    return pins


def test_every_dependency_is_pinned():
    pins = _pins(ROOT / ".ci" / "constraints.txt")
    missing = sorted(set(_requirements()) - set(pins))
    assert missing == [], f"not in .ci/constraints.txt (run .ci/lock): {missing}"


def test_the_lowest_run_uses_pyprojects_lower_bounds():
    requirements = _requirements()
    lowest = _pins(ROOT / ".ci" / "lowest-overrides.txt")
    locked = _pins(ROOT / ".ci" / "constraints-lowest.txt")
    for name in ("numpy", "scipy"):
        bound = re.search(r">=\s*([0-9.]+)", requirements[name]).group(1)
        (version,) = lowest[name]
        # 1.11 admits 1.11.0; the oldest release on the index may be a patch above it
        assert version.split(".")[:2] == bound.split(".")[:2], (name, version, bound)
        assert locked[name] == [version]
