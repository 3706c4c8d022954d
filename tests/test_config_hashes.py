"""Every cell of every shipped preset keeps its configuration hash (stored runs are named by
it): recorded by tests/fixtures/config_hashes.py on the code before the settings were
declared per field and per algorithm block."""

from __future__ import annotations

import json

from tests.fixtures.config_hashes import FIXTURE, current_hashes


def test_every_shipped_cell_keeps_its_config_hash():
    recorded = json.loads(FIXTURE.read_text())
    now = current_hashes()
    changed = sorted(k for k in recorded if now.get(k) != recorded[k])
    assert not changed, f"{len(changed)} cells changed hash, e.g. {changed[:5]}"
    assert set(now) == set(recorded)
