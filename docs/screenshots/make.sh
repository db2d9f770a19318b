#!/usr/bin/env bash
# Regenerate the screenshots of the sample recordings and the demo in the native rerun
# viewer, headless. Needs: apt-get install -y xvfb mesa-vulkan-drivers;
# pip install rerun-sdk==0.36.3; a release build (cargo build --release).
# rerun 0.36.3 exits 102 after writing the screenshot (its own bug), so that code passes.
set -euo pipefail
cd "$(dirname "$0")/../.."
dahm=target/release/dahm
$dahm plan --model models/vgt20.urdf --target 18138362844838613728 --seed 1 \
  --save recordings/samples/plan_2d_crosses.rrd > /dev/null
$dahm twin transition --from 333 --to 666 --save recordings/samples/twin_333_666.rrd > /dev/null
$dahm demo --out out/demo --save out/demo/demo.rrd > /dev/null
shot() {
  local rrd=$1 png=$2 code=0
  timeout 180 xvfb-run -a -s "-screen 0 1600x1000x24" rerun --renderer vulkan \
    --window-size 1600x1000 --screenshot-to "$png" "$rrd" > /dev/null 2>&1 || code=$?
  if [ "$code" != 0 ] && [ "$code" != 102 ]; then
    echo "rerun failed ($code) on $rrd" >&2
    exit 1
  fi
  echo "$png"
}
shot recordings/samples/twin_333_666.rrd docs/screenshots/twin_333_666.png
shot recordings/samples/plan_2d_crosses.rrd docs/screenshots/plan_2d_crosses.png
shot out/demo/demo.rrd docs/screenshots/demo.png
# Half size (the viewer renders at 2x): 1600 x 1000, small enough to commit.
python3 - <<'PY'
from PIL import Image
for name in ["twin_333_666", "plan_2d_crosses", "demo"]:
    path = f"docs/screenshots/{name}.png"
    im = Image.open(path)
    im.resize((im.width // 2, im.height // 2), Image.LANCZOS).save(path, optimize=True)
PY
