#!/usr/bin/env bash
# Keep a running PPO behaviour run across sessions: copy what resuming and exporting it
# need (config, logs, resume state, the latest, the 5 best and the medium-candidate
# checkpoints, replay chunks)
# from runs/behavior/ppo_MAP/ into the committed behavior_runs/ppo_MAP/. Run it while the
# run goes on (every file is copied whole; resume.msgpack is written atomically by the
# learner), then commit. scripts/train_behavior_ppo.sh restores from there when
# runs/behavior/ppo_MAP/ does not exist (a fresh clone).
#   scripts/save_behavior_run.sh MAP [--no-replay]
# --no-replay leaves the replay chunks out (they are most of the size: ~2.7 MB per
# evaluation on 9m_vs_10m): for a run whose medium and medium-replay data come from another
# run (`hissd behavior export --medium-run`), such as one fine-tuned from another map.
set -euo pipefail
cd "$(dirname "$0")/.."
map=$1 replay=yes
[ "${2:-}" = "--no-replay" ] && replay=no
src="runs/behavior/ppo_$map" dst="behavior_runs/ppo_$map"
[ -f "$src/resume.msgpack" ] || { echo "$src: no resume state yet" >&2; exit 2; }
mkdir -p "$dst/replay"
cp "$src/resume.msgpack" "$dst/resume.msgpack.tmp" && mv "$dst/resume.msgpack.tmp" "$dst/resume.msgpack"
cp "$src/config.json" "$src/evaluations.jsonl" "$src/metrics.jsonl" "$dst/"
keep=$(python3 - "$src" <<'PY'
import json, sys
curve = [json.loads(l) for l in open(f"{sys.argv[1]}/evaluations.jsonl") if l.strip()]
best = sorted(curve, key=lambda e: -e["sampled_win_rate"])[:5]
top = best[0]["sampled_win_rate"]
# and the medium candidates (0.4, 0.5 and 0.6 of the best so far), which a resumed run
# on a fresh clone would otherwise have lost by the time it is exported
medium = [min(curve, key=lambda e: abs(e["sampled_win_rate"] - f * top)) for f in (0.4, 0.5, 0.6)]
kept = {e["update"] for e in best + medium} | {curve[-1]["update"]}
print(" ".join(f"ckpt_{u:05d}" for u in sorted(kept)))
PY
)
rm -f "$dst"/ckpt_*
for name in $keep; do cp "$src/$name.msgpack" "$src/$name.json" "$dst/"; done
if [ "$replay" = yes ]; then cp "$src"/replay/chunk_*.h5 "$dst/replay/"; fi
echo "saved $src -> $dst ($(du -sh "$dst" | cut -f1)): $keep"
