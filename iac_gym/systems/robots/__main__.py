"""``python -m iac_gym.systems.robots``: extract the shipped trees (JSON) from the shipped URDFs.

``--strip SOURCE NAME`` first copies the URDF ``SOURCE`` (e.g. example-robot-data's) to
``NAME.urdf`` here without its visual, collision, Gazebo and transmission elements (the
dynamics read only links' inertials and joints). Needs Pinocchio (``pip install 'iac-gym[robots]'``).
"""

from __future__ import annotations

import argparse
import xml.etree.ElementTree as ET
from pathlib import Path

DROPPED = ("visual", "collision", "gazebo", "transmission", "material")


def strip(source: Path, target: Path) -> None:
    """Copy the URDF ``source`` to ``target`` without the elements of ``DROPPED``."""
    tree = ET.parse(source)
    root = tree.getroot()
    for parent in list(root.iter()):
        for child in list(parent):
            if child.tag in DROPPED:
                parent.remove(child)
    ET.indent(tree, space="  ")
    header = (f"<?xml version=\"1.0\" ?>\n<!-- {source.name} without its visual, collision, Gazebo and "
              f"transmission elements (python -m iac_gym.systems.robots --strip) -->\n")
    target.write_text(header + ET.tostring(root, encoding="unicode") + "\n")


def main() -> None:
    from iac_gym.systems.rigid_body import write_shipped_trees

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--strip", nargs=2, metavar=("SOURCE", "NAME"), help="copy a URDF here, stripped, first")
    args = parser.parse_args()
    if args.strip:
        source, name = Path(args.strip[0]), args.strip[1]
        strip(source, Path(__file__).parent / f"{name}.urdf")
        print(f"wrote {name}.urdf from {source}")
    for path in write_shipped_trees():
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
