#!/usr/bin/env bash
# eval_bundle.sh BUNDLE OUT_DIR: a training run's bundle evaluated as in MODEL_CARD.md "Model v3".
# The bundle's UNet gets the default model's LSTM if it has none (convert.py merge) and a humanoid
# calibration (mib calibrate on the train split); then `mib eval` on the left-out actions (the wave
# and raise-both-hands takes, every 8th window), the val split (every 4th), and the pool's
# validation subjects with the foreign clips at their own rates (0.5 s and 1 s gaps). DDIM-5,
# seed 0; L2P on the default bundle's statistics. Outputs: OUT_DIR/{leftout,val,foreign}.{txt,json}
# (the model rows raw and cleaned); weights_convert/eval_tables.py turns them into tables.
# Extra `mib eval` options (e.g. MIB_EVAL_ARGS="--samples 8") come from the environment.
# Run from the repository root after `cargo xtask data` and `cargo build --release -p mib-cli`.
set -euo pipefail
[ $# -eq 2 ] || { echo "usage: $0 BUNDLE OUT_DIR" >&2; exit 2; }
BUNDLE=$1; E=$2; mkdir -p "$E"
M=./target/release/mib; read -r -a X <<< "${MIB_EVAL_ARGS:-}"; PY=weights_convert/.venv/bin/python
DEF=crates/mib-model/assets/default.mib.safetensors
if "$PY" -c 'import sys; sys.path.insert(0, "weights_convert"); from mib_ref.bundle import read_bundle; sys.exit(read_bundle(sys.argv[1])[2] is None)' "$BUNDLE"; then
  cp "$BUNDLE" "$E/merged.mib.safetensors"
else
  "$PY" weights_convert/convert.py merge "$BUNDLE" "$DEF" -o "$E/merged.mib.safetensors"
fi
$M calibrate data/bandai2/train --force --model "$E/merged.mib.safetensors" -o "$E/model.mib.safetensors"
B=$E/model.mib.safetensors
mapfile -t LEFT < <(find data/bandai2/train data/bandai2/val \( -name '*wave-*' -o -name '*raise-up-both-hands*' \) | sort)
$M eval "${LEFT[@]}" --methods interp,model --gaps 5,10,15,30 --every 8 --model "$B" --stats $DEF "${X[@]}" --json "$E/leftout.json" > "$E/leftout.txt"
$M eval data/bandai2/val --methods interp,model --gaps 5,15,30 --every 4 --model "$B" --stats $DEF "${X[@]}" --json "$E/val.json" > "$E/val.txt"
# exit 2 if a clip is refused; the JSON lists it, the others are evaluated
$M eval data/pool/val ../shared/data/foreign crates/mib-core/tests/data/test_mocapbank.bvh --methods interp,model \
  --seconds 0.5,1.0 --model "$B" "${X[@]}" --json "$E/foreign.json" > "$E/foreign.txt" || [ $? -eq 2 ]
