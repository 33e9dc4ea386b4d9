"""Regenerate this folder's CRD schemas from KubeRay's CRD YAML files (not part of the test run).

    python tests/data/kuberay-crds/strip_crds.py <folder with ray.io_rayclusters.yaml, ray.io_rayjobs.yaml>

Keeps the whole CustomResourceDefinition of each kind the tests validate, with only its ``v1`` version and
without the ``description`` strings (documentation only: a Kubernetes structural schema's descriptions
do not change what validates). A *property* that happens to be named ``description`` is kept.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import yaml

HERE = Path(__file__).resolve().parent
FILES = ["ray.io_rayclusters.yaml", "ray.io_rayjobs.yaml"]


def strip(node, in_properties: bool = False):
    """The schema without description strings; inside a ``properties`` map the keys are field names."""
    if isinstance(node, list):
        return [strip(x) for x in node]
    if not isinstance(node, dict):
        return node
    out = {}
    for key, value in node.items():
        if not in_properties and key == "description" and isinstance(value, str):
            continue
        out[key] = strip(value, in_properties=not in_properties and key == "properties" and isinstance(value, dict))
    return out


def main(source: Path) -> None:
    for name in FILES:
        crd = yaml.load((source / name).read_text(), Loader=yaml.CSafeLoader)
        crd["spec"]["versions"] = [v for v in crd["spec"]["versions"] if v["name"] == "v1"]
        (HERE / name.replace(".yaml", ".json")).write_text(json.dumps(strip(crd), separators=(",", ":")) + "\n")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
