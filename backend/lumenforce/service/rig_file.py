"""Writing the settings changed in the dashboard back into RIG.toml, so a restart keeps them.

The file is edited, not regenerated (tomlkit keeps the operator's comments, order and other
sections), only the sections the dashboard sets are replaced ([safety] cf_limit_N and
stop_on_limit, [segmentation], [guidewire], [calibration]), and the result is validated as
RIG.toml is at start before it replaces the old file (atomically, the old one kept as
RIG.toml.bak). A file that cannot be parsed or written is an error naming it; nothing is
changed then.
"""

from __future__ import annotations

import os
import shutil
import tomllib
from pathlib import Path
from typing import Any

import tomlkit
from tomlkit.exceptions import TOMLKitError

from lumenforce.errors import LumenForceError
from lumenforce.service.config import rig_config_from_dict


class RigFileError(LumenForceError):
    """RIG.toml cannot be read, would not be valid, or cannot be written (names the file)."""


def write_settings(path: Path, sections: dict[str, dict[str, Any]]) -> list[str]:
    """Set `sections` ({section: {key: value}}; a None value removes the key) in the RIG.toml
    at path (created when missing). Returns the "section.key" names written."""
    try:
        text = path.read_text(encoding="utf-8") if path.exists() else ""
        doc = tomlkit.parse(text)
    except (OSError, UnicodeDecodeError, TOMLKitError) as exc:
        raise RigFileError(f"{path}: cannot be read as TOML ({exc})") from None
    written: list[str] = []
    for name, values in sections.items():
        table = doc.get(name)
        if table is None or not isinstance(table, dict):
            table = tomlkit.table()
            doc[name] = table
        for key, value in values.items():
            if value is None:
                table.pop(key, None)
                continue
            table[key] = value
            written.append(f"{name}.{key}")
    new_text = tomlkit.dumps(doc)
    try:  # the same validation as at start, with the file's own folder for relative paths
        rig_config_from_dict(tomllib.loads(new_text), str(path), path.parent.resolve(), {})
    except LumenForceError as exc:
        raise RigFileError(f"{path}: the settings would not be a valid RIG.toml ({exc}); "
                           "nothing was written") from None
    tmp = path.with_name(path.name + ".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(new_text, encoding="utf-8")
        if path.exists():
            shutil.copy2(path, path.with_name(path.name + ".bak"))
        os.replace(tmp, path)  # atomic: the old file or the new one, never half of either
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise RigFileError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    return written
