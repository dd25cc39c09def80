import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = Path(__file__).resolve().parent / "fixtures"
EXAMPLES = ROOT / "examples"

# Compiled models are cached between runs in the repository's build folder
# (a test that needs a cold cache sets its own).
os.environ.setdefault("BGC_CACHE_DIR", str(ROOT / "build" / "cache"))
# Every intermediate form is checked by its verifier between passes (bgc/verify.py).
os.environ.setdefault("BGC_VERIFY", "1")
sys.path.insert(0, str(ROOT))


@pytest.fixture
def fixtures():
    return FIXTURES


def write(tmp_path, text, name="m.bg"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)
