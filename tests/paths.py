"""Where the tests find the repository's files and the shared recordings.

``SHARED_DATA`` is the folder of real recordings beside the repository
(``../shared/data`` from the repo root, as the shipped configs name it);
tests that read it are marked ``shared`` and skipped when it is absent
(a fresh clone without the shared data).
"""

from __future__ import annotations

from pathlib import Path

#: the repository's root folder
REPO = Path(__file__).resolve().parents[1]
#: the shipped experiment configs
CONFIGS = REPO / "configs"
#: the shipped virtual-lab datasets
DATASETS = REPO / "datasets"
#: the benchmark and helper scripts
SCRIPTS = REPO / "scripts"
#: the real recordings beside the repository
SHARED_DATA = REPO.parent / "shared" / "data"
