"""Where the package's data files are: config/, urdf/, launch/ of the installed package or this checkout.

colcon and pip install them into share/vs6577 (setup.py data_files); a checkout (or an editable
install) has them beside the Python packages. One lookup for all of them, so the robot model,
the experiment's parameters and the URDF always come from the same place.
"""

from __future__ import annotations

import sys
from pathlib import Path

PACKAGE = "vs6577"


def _roots() -> list[Path]:
    roots = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            roots.append(Path(get_package_share_directory(PACKAGE)))
        except (PackageNotFoundError, ValueError, OSError):  # OSError: no AMENT_PREFIX_PATH (not a ROS install)
            pass
    except ImportError:
        pass
    checkout = Path(__file__).resolve().parents[1]
    # a checkout first: an editable install's share/ may hold an older copy
    if (checkout / "package.xml").exists():
        roots.insert(0, checkout)
    roots.append(Path(sys.prefix) / "share" / PACKAGE)
    return roots


def share_file(*parts: str) -> Path:
    """The first existing share/vs6577/<parts>; FileNotFoundError naming every place looked in."""
    tried = []
    for root in _roots():
        p = root.joinpath(*parts)
        if p.exists():
            return p
        tried.append(str(p))
    raise FileNotFoundError(f"{'/'.join(parts)} of package {PACKAGE} not found; looked in {', '.join(tried)}")


def installed(package: str) -> bool:
    """A ROS package is in the ament index (the launch files start robot_state_publisher, RViz and
    move_group only where they are)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        get_package_share_directory(package)
    except PackageNotFoundError:
        return False
    return True
