#!/usr/bin/env python3
"""Golden data for the PLY writer (crates/pipeline/tests/ply_golden.rs): reads testdata/ply/small.ply with the
independent `plyfile` reader and writes every vertex to testdata/ply/small_plyfile.csv (float32 values written
exactly, as repr of the float64 they widen to).
Run from the project root:  pip install plyfile numpy && python3 tools/golden_plyfile.py
"""
import pathlib

from plyfile import PlyData

ROOT = pathlib.Path(__file__).resolve().parent.parent
ply = PlyData.read(str(ROOT / "testdata/ply/small.ply"))
assert ply.elements[0].name == "vertex" and not ply.text and ply.byte_order == "<"
v = ply["vertex"]
names = ["x", "y", "z", "red", "green", "blue", "sigma"]
assert [p.name for p in v.properties] == names
with open(ROOT / "testdata/ply/small_plyfile.csv", "w") as f:
    f.write(",".join(names) + "\n")
    for row in v.data:
        f.write(",".join(repr(float(row[n])) if n in ("x", "y", "z", "sigma") else str(int(row[n])) for n in names))
        f.write("\n")
print(f"{len(v.data)} vertices")
