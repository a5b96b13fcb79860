"""Repository-wide pytest setup: every test run gets its own ROS_DOMAIN_ID and ROS_LOG_DIR.

The domain id is derived from the pytest process id so that two runs on one machine (two CI jobs,
a developer and CI) never see each other's topics; child processes inherit it.
"""

import os
import tempfile
import warnings


def _domain_id_for(pid: int) -> int:
    # FastDDS accepts 0..232; keep 0 (the default everybody uses) and 1..9 (humans) out.
    return 10 + pid % 200


if "FPR_TEST_DOMAIN_FIXED" not in os.environ:
    os.environ["ROS_DOMAIN_ID"] = str(_domain_id_for(os.getpid()))
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="fpr_roslog_"))
os.environ.setdefault("MAVLINK20", "1")
# Creating a node imports lark, which warns on import under new Pythons; not ours to fix.
warnings.filterwarnings("ignore", category=DeprecationWarning, module="lark")
