#!/usr/bin/env bash
# The ten points of issue 22 (a designer's own room), run with the qadasim of TREE:
#   bash scripts/issue22_points.sh TREE OUT      (e.g. a worktree of fd6b1da for "before", . for now)
# Writes OUT/log.txt. The office comes from this checkout's scenes/office.toml, with absolute paths,
# and three variants: another aperture without [calibration], the cabinet through a wall, no furniture.
set -u
here=$(cd "$(dirname "$0")/.." && pwd); tree=$(cd "$1" && pwd); out=$(mkdir -p "$2" && cd "$2" && pwd)
py=${PYTHON:-$here/.venv/bin/python}
q() { PYTHONPATH=$tree "$py" -m qadasim "$@"; }
p() { PYTHONPATH=$tree "$py" "$@"; }
export QADASIM_PROBES_DIR=$out/probes
cd "$out"
"$py" - "$here" <<'PY'
import sys
here = sys.argv[1]
s = open(f"{here}/scenes/office.toml").read().replace("../assets", f"{here}/assets")
open("office.toml", "w").write(s)
open("office_ap.toml", "w").write(s.replace("side_mm = 2.75\nheight_mm = 2.55", "side_mm = 2.5\nheight_mm = 1.0"))
open("office_wall.toml", "w").write(s.replace("translate_m = [2.7, 2.5, 0.0]", "translate_m = [2.7, 2.9, 0.0]"))
out, skip = [], False
for line in s.split("\n"):
    if line.startswith("[[room.meshes]]"):
        skip = True
        continue
    if skip and line.startswith("["):
        skip = False
    if not skip:
        out.append(line)
open("office_empty.toml", "w").write("\n".join(out))
PY
cat > study.toml <<'T'
name = "office-floor"
scene = "office.toml"
realizations = 3
algorithms = ["lm"]
chunk_poses = 40
[poses]
grid = { x_m = [0.2, 3.8], y_m = [0.2, 2.8], step_m = 0.6, z_m = 0.0 }
[noise]
mode = "physical"
[engine]
name = "raytrace"
samples = 1024
paths = 64
T
cat > pstudy.toml <<'T'
name = "p"
scene = "office_empty.toml"
realizations = 2
algorithms = ["lm"]
[poses]
grid = { x_m = [0.5, 3.5], y_m = [0.5, 2.5], step_m = 1.0, z_m = 0.0 }
[noise]
mode = "physical"
[engine]
name = "hybrid"
probe_step_m = 0.5
directions = 32
degree = 8
replicas = 2
T
{
echo "== 1 study --report in the office (ray-traced: cells without a pose)"
q study study.toml --out study --report --quiet 2>&1 | tail -2
echo "== 2 validate --quick in the furnished office"
q validate office.toml --quick --out val --quiet 2>&1 | tail -2
echo "== 3 aperture 2.5 mm at 1.0 mm, no [calibration]: locate at the room centre"
q locate office_ap.toml --pose 2.0 1.5 0 0 0 0 --engine analytic 2>&1 | tail -3
echo "== 4 locate in the office: the default engine"
q locate office.toml --pose 1.6 1.2 0 0 0 0 2>&1 | tail -5
echo "== 5 the study page: the paper's section"
if [ -f study/report/index.html ]; then grep -c "Against the paper" study/report/index.html; else echo "(no page)"; fi
echo "== 6 per-row counts"
p -c "import pyarrow.parquet as pq; t=pq.read_table('study/results.parquet'); print([c for c in t.column_names if c.startswith('n_')])" 2>&1 | tail -1
echo "== 7 design: a hood sweep from 0 in the empty office"
q design office_empty.toml --vary hood.height=0..6mm --vary hood.inner_side=6..12mm --steps 3 --quick --realizations 0 \
  --no-tolerance --probe-step-m 0.5 --directions 32 --degree 8 --replicas 2 --out design --quiet 2>&1 | tail -1
p -c "import json; s=json.load(open('design/design.json')); print('\n'.join(c for c in s['conclusions'] if c.startswith(('9 designs', 'Best', 'Least', 'Warning'))))" 2>&1 | tail -5
echo "== 8 the cabinet pushed through a wall"
q scene office_wall.toml 2>&1 | tail -1
echo "== 9 probes from 'probes build', then a study with the same probe options"
q probes build office_empty.toml --probe-step-m 0.5 --directions 32 --degree 8 --replicas 2 --quiet 2>&1 | tail -1
q study pstudy.toml --out pst 2>&1 | grep -i "probe" | head -3
echo "== 10 exports"
p -c "from qadasim.study.store import read_dataframe, to_xarray; print('to_xarray', dict(to_xarray(read_dataframe('study')).sizes))" 2>&1 | tail -1
q export study --out t.mat 2>&1 | tail -1
} > log.txt 2>&1
echo "$out/log.txt"
