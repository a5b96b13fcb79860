"""Repository-wide pytest setup: every test run gets its own ROS_DOMAIN_ID and ROS_LOG_DIR, and
the tests exercise the packages' sources.

The domain id (and the tests' ports) come from a slot the run holds a lock on
(tests/helpers/slot.py), so that two runs on one machine (two CI jobs, a developer and CI) never
see each other's topics; child processes inherit it.

Sources, not a possibly stale copy under install/: pytest's importlib mode names a package's
test modules `<package>.test.*`, which turns the package's top directory into a namespace
package `<package>` that hides the real one. Each package with tests is loaded from its source
tree instead, keeping the top directory on its path so that `<package>.test` still resolves;
child processes get the sources via PYTHONPATH.
"""

import importlib.util
import os
import sys
import tempfile
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tests.helpers.slot import DOMAIN_BASE, claim_slot  # noqa: E402

if "FPR_TEST_SLOT" not in os.environ:
    os.environ["FPR_TEST_SLOT"] = str(claim_slot(os.getpid()))
if "FPR_TEST_DOMAIN_FIXED" not in os.environ:
    os.environ["ROS_DOMAIN_ID"] = str(DOMAIN_BASE + int(os.environ["FPR_TEST_SLOT"]))
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="fpr_roslog_"))
os.environ.setdefault("MAVLINK20", "1")
# Creating a node imports lark, which warns on import under new Pythons; not ours to fix.
warnings.filterwarnings("ignore", category=DeprecationWarning, module="lark")


def _use_package_sources(repo: Path) -> None:
    roots = []
    for pkg_root in sorted(repo.glob("fpr_*")):
        name, src = pkg_root.name, pkg_root / pkg_root.name
        if not (src / "__init__.py").is_file() or not (pkg_root / "test").is_dir():
            continue
        mod = sys.modules.get(name)
        if mod is None or getattr(mod, "__file__", None) is None:
            spec = importlib.util.spec_from_file_location(
                name, src / "__init__.py", submodule_search_locations=[str(src), str(pkg_root)]
            )
            mod = importlib.util.module_from_spec(spec)
            sys.modules[name] = mod
            spec.loader.exec_module(mod)
        roots.append(str(pkg_root))
    os.environ["PYTHONPATH"] = os.pathsep.join(
        p for p in (*roots, os.environ.get("PYTHONPATH", "")) if p
    )


_use_package_sources(Path(__file__).resolve().parent)
