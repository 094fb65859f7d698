#!/usr/bin/env bash
# The device check of issue 9, for a session lent a GPU machine (docs/performance.md):
# GPU tests, the throughput ladder with per-stage times, and a short full-size compaction,
# everything written under $OUT. Run from the repository root, e.g. through the device
# tool with `carry: [".gl", "dist"]`:
#
#   bash scripts/device-check.sh            # GPU tests, ladder, full-size (~9 min)
#   bash scripts/device-check.sh recovery   # issue 6's recovery test (~4 min): a second call
#   bash scripts/device-check.sh swell      # issue 20: converged disintegrations timed (~6 min)
#
# (one device call runs 10 minutes at most, hence the two parts).
# It uses dist/tabletdem (and dist/tests/*, test executables built here with
# `cargo test --release --no-run`) when there is no cargo on the machine. Vulkan's loader
# comes from .gl/*.deb (the device README's recipe) when the machine has none.
set -u
OUT=${OUT:-/tmp/out}
mkdir -p "$OUT"
PART=${1:-main}
case "$PART" in
    main | recovery | swell) ;;
    *) echo "device-check.sh: unknown part '$PART' (allowed: main, recovery, swell)" >&2; exit 2 ;;
esac
exec > >(tee "$OUT/device-check-$PART.log") 2>&1

if ! ldconfig -p | grep -q libvulkan && ls .gl/*.deb > /dev/null 2>&1; then
    for f in .gl/*.deb; do dpkg -x "$f" /; done
    ldconfig
fi
if [ -f /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json ]; then
    export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
fi
export TABLETDEM_REQUIRE_GPU=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv || true

if command -v cargo > /dev/null; then
    cargo build --release || exit 1
    BIN=target/release/tabletdem
    TESTS="cargo test --release --test gpu --test gpu_engine --test gpu_forces --test gpu_maps --test memory"
else
    BIN=dist/tabletdem
    TESTS=""
fi
"$BIN" devices

if [ "$PART" = recovery ]; then
    echo "== issue 6: synthetic recovery on the article's 10,000-sphere tablet, batched on the GPU"
    if command -v cargo > /dev/null; then
        timeout 300 cargo test --release --test calibrate a_profile_made_with_known \
            -- --ignored --nocapture
    else
        for t in dist/tests/calibrate-*; do
            timeout 300 "$t" a_profile_made_with_known --ignored --nocapture
        done
    fi
    exit
fi

if [ "$PART" = swell ]; then
    echo "== issue 20: the quick-start (300 spheres, equilibrium coupling, 10 s) on the GPU"
    /usr/bin/time -f "quick-start wall %e s" timeout 200 "$BIN" run --backend gpu --quiet \
        --output "$OUT/qs" --force
    echo "== issue 20: the 2,000-sphere tablet, equilibrium coupling, 3 s (CPU: 404 s)"
    mkdir -p "$OUT/swell2000"
    sed -e 's/count = 300 }/count = 2000 }/' -e 's/^radius_m = 0.3106e-3/radius_m = 0.585e-3/' \
        -e 's/^end_time_s = 10/end_time_s = 3/' configs/quickstart.toml > "$OUT/swell2000/config.toml"
    printf '\n[analysis]\nenabled = false\n' >> "$OUT/swell2000/config.toml"
    /usr/bin/time -f "2,000-sphere run wall %e s" timeout 330 "$BIN" run "$OUT/swell2000/config.toml" \
        --backend gpu --quiet --output "$OUT/swell2000/run" --force
    rm -rf "$OUT/qs/snapshots" "$OUT/qs/vtu" "$OUT/qs/maps" "$OUT/swell2000/run/vtu" \
        "$OUT"/*/checkpoints "$OUT"/swell2000/run/checkpoints
    exit
fi

echo "== GPU tests"
if [ -n "$TESTS" ]; then
    $TESTS 2>&1 | tail -40
else
    for t in dist/tests/*; do
        echo "-- $t"
        "$t" 2>&1 | tail -8
    done
fi

echo "== throughput ladder (dense lattice tablet)"
timeout 240 "$BIN" bench --engines both --stages --budget 1e8 --order shuffled,spatial,lattice \
    --particles 10000,100000,300000,1000000,3000000 --output "$OUT/bench"

echo "== the table for docs/performance.md (issue 23): particle-steps/s, stage split, and the"
echo "   memory traffic the rate implies (bench's model, gpu_bytes_per_step) against the card's"
CARD=$(nvidia-smi --query-gpu=name --format=csv,noheader 2>/dev/null | head -1)
case "$CARD" in
    *H100*PCIe*) PEAK_GBS=2000 ;;
    *H100*) PEAK_GBS=3350 ;;
    *H200*) PEAK_GBS=4800 ;;
    *) PEAK_GBS=0 ;;
esac
if command -v python3 > /dev/null && [ -f "$OUT/bench/bench.json" ]; then
    python3 - "$OUT/bench/bench.json" "$PEAK_GBS" "$CARD" <<'PY'
import json, sys
rows, peak, card = json.load(open(sys.argv[1])), float(sys.argv[2]), sys.argv[3]
print(f"card: {card or 'unknown'}; peak bandwidth {peak:.0f} GB/s" if peak else "card bandwidth unknown")
print("| engine | order | particles | particle-steps/s | stages | modelled GB/s | of the card's |")
print("|---|---|---|---|---|---|---|")
for r in rows:
    if r.get("skipped"):
        print(f"| {r['engine']} | {r['order']} | {r['particles']:,} | skipped: {r['skipped']} | | | |")
        continue
    per_step = [(k, t) for k, t in r.get("stages", []) if k != "rebuild"]
    total = sum(t for _, t in per_step) or 1.0
    stages = ", ".join(f"{k} {100 * t / total:.0f}%" for k, t in per_step)
    gbs = r.get("modelled_gb_per_s")
    share = f"{100 * gbs / peak:.0f}%" if gbs and peak else "—"
    print(f"| {r['engine']} | {r['order']} | {r['particles']:,} | {r['particle_steps_per_s']:.3g} | {stages} | {gbs:.0f} | {share} |" if gbs
          else f"| {r['engine']} | {r['order']} | {r['particles']:,} | {r['particle_steps_per_s']:.3g} | {stages} | — | — |")
PY
else
    echo "(no python3: the bench table above has the modelled GB/s column; the card's peak is ${PEAK_GBS} GB/s)"
fi

echo "== full-size compaction, 150 s of it (PH101 eps0 = 15%, article's speed and dt)"
mkdir -p "$OUT/full"
sed 's/^name = .*/name = "device_check_full_size"/' configs/full-size/ph101_eps15.toml \
    > "$OUT/full/config.toml"
printf '\n[output]\ncheckpoint_every_outputs = 5\ncheckpoint_interval_s = 0\n' >> "$OUT/full/config.toml"
timeout 150 "$BIN" compact "$OUT/full/config.toml" --backend gpu --output "$OUT/full/run" --force
ls -la "$OUT/full/run" || true
rm -rf "$OUT/full/run/checkpoints"
