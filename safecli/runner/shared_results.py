"""Ray on several machines: every worker must see the driver's results folder.

Resumable checkpoints, Two-DQN's shared stage-1 states, value-iteration caches and kept
policies live in the results folder, not in the database. A worker on another machine
writing them to its own local disk would make resumption, stage-1 reuse and
``load_policy`` silently depend on which machine a job landed on. So before any job is
sent, the driver writes a marker file with a fresh token into the results folder (as an
absolute path) and one task pinned to each alive Ray node reads it back; any node that does
not see that very file fails the command with a message naming the node and the folder.
The folder is the SQLite file's ``<name>.results/`` or, with PostgreSQL, ``$SAFECLI_RESULTS``:
point it at a shared filesystem (NFS, a cluster volume) mounted at the same path everywhere.
"""

from __future__ import annotations

import secrets
from pathlib import Path

from safecli.config import ConfigError

MARKER_PREFIX = ".safecli-ray-check-"
TIMEOUT_S = 120.0


def read_marker(path: str) -> str | None:
    """On a worker: the marker's contents, or None if this machine does not see it."""
    try:
        return Path(path).read_text()
    except OSError:
        return None


def verdict(results_dir: Path, seen: dict[str, bool]) -> None:
    """Raise `ConfigError` naming the nodes that do not see ``results_dir``."""
    blind = sorted(node for node, ok in seen.items() if not ok)
    if blind:
        raise ConfigError(
            f"Ray node(s) {', '.join(blind)} do not see the results folder {results_dir} "
            "(checkpoints, stage-1 states, value-iteration caches, kept policies); mount it "
            "at the same path on every node, or set SAFECLI_RESULTS to a shared folder"
        )


def check_shared_results(ray, results_dir: str | Path) -> Path:
    """Check that every alive node sees ``results_dir``; return it as an absolute path."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    folder = Path(results_dir).resolve()
    folder.mkdir(parents=True, exist_ok=True)
    token = secrets.token_hex(16)
    marker = folder / f"{MARKER_PREFIX}{token}"
    marker.write_text(token)
    try:
        probe = ray.remote(num_cpus=0)(read_marker)
        refs = {}
        for node in ray.nodes():
            if not node.get("Alive"):
                continue
            name = f"{node.get('NodeManagerAddress', '?')} ({node['NodeID'][:8]})"
            strategy = NodeAffinitySchedulingStrategy(node_id=node["NodeID"], soft=False)
            refs[name] = probe.options(scheduling_strategy=strategy).remote(str(marker))
        try:
            seen = {name: ray.get(ref, timeout=TIMEOUT_S) == token for name, ref in refs.items()}
        except Exception as e:  # a node that cannot even run the probe
            raise ConfigError(f"cannot check the Ray nodes' results folder: {e}") from None
        verdict(folder, seen)
    finally:
        marker.unlink(missing_ok=True)
    return folder
