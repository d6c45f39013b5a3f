"""The Crazyflie's persistent storage (its EEPROM key-value store), as a folder beside the card.

The firmware keeps persistent parameters (``prm/group.name``), the Lighthouse
geometry and calibration it was asked to persist, and the radio
configuration across power cycles. The mock keeps the same in
``storage.json`` in its state folder, so a mock started again on the same
folder is the same Crazyflie; without a folder it forgets on exit, as a
fresh Crazyflie would.
"""
from __future__ import annotations

import json
from pathlib import Path

from lhlink.protocol import output


class Storage:
    FILE = "storage.json"

    def __init__(self, folder: Path | str | None = None):
        self.folder = Path(folder) if folder is not None else None
        self._data: dict[str, bytes] = {}
        path = self._path
        if path is not None and path.exists():
            self._data = {k: bytes.fromhex(v) for k, v in json.loads(path.read_text()).items()}

    @property
    def _path(self) -> Path | None:
        return self.folder / self.FILE if self.folder is not None else None

    def get(self, key: str) -> bytes | None:
        return self._data.get(key)

    def store(self, key: str, value: bytes) -> bool:
        """Keep ``value``; False (and nothing changed) when the folder does not take it."""
        before = dict(self._data)
        self._data[key] = bytes(value)
        return self._save(before)

    def delete(self, key: str) -> bool:
        before = dict(self._data)
        found = self._data.pop(key, None) is not None
        return found and self._save(before)

    def keys(self, prefix: str = "") -> list[str]:
        return sorted(k for k in self._data if k.startswith(prefix))

    def _save(self, before: dict[str, bytes]) -> bool:
        path = self._path
        if path is None:
            return True
        try:
            output.write(path, json.dumps({k: v.hex() for k, v in sorted(self._data.items())},
                                          indent=1), force=True)  # its own file, whole each time
        except OSError:  # a full disk, a symlink put there: the EEPROM write fails
            self._data = before
            return False
        return True
