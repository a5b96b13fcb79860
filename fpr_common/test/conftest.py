"""Make the tests exercise this package's sources, not a possibly stale copy under install/.

pytest's importlib mode names these test modules `fpr_common.test.*`, which turns the
package's top directory into a namespace package `fpr_common` that hides the real one.
Load the real package from the source tree instead, keeping the top directory on its path so
that `fpr_common.test` still resolves; child processes get the sources via PYTHONPATH.
"""

import importlib.util
import os
import sys
from pathlib import Path

_PKG_ROOT = Path(__file__).resolve().parents[1]
_SRC_PKG = _PKG_ROOT / "fpr_common"

_mod = sys.modules.get("fpr_common")
if _mod is None or getattr(_mod, "__file__", None) is None:
    _spec = importlib.util.spec_from_file_location(
        "fpr_common",
        _SRC_PKG / "__init__.py",
        submodule_search_locations=[str(_SRC_PKG), str(_PKG_ROOT)],
    )
    _mod = importlib.util.module_from_spec(_spec)
    sys.modules["fpr_common"] = _mod
    _spec.loader.exec_module(_mod)
    os.environ["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(_PKG_ROOT), os.environ.get("PYTHONPATH", "")) if p
    )
