#!/bin/bash
# Reproduces the candidate table of the README ("Safety layer"). Run from the repository
# root after `cargo build --release --bin lab`:
#   docs/layer/table.sh [SEED]        (default seed 1)
# Each docs/layer/*.toml is a `lab suite --layer` file; a line `# flags: ...` in it adds
# those lab suite flags (e.g. --disturbance-frame error).
set -e
seed=${1:-1}
echo "| candidate | suite coll open | coll blocked | stalls | excess m med/p95 | RMSE med x/y/th | ellipse RMSE X/Y/theta | ellipse clearance m | ellipse collision |"
echo "|---|---|---|---|---|---|---|---|---|"
for f in docs/layer/*.toml; do
  n=$(basename $f .toml)
  flags=$(sed -n 's/^# flags: //p' $f)
  out=$(./target/release/lab suite --controller asmc --no-timing --no-plots --quiet --seed $seed --layer $f $flags --out runs/layer-$n-seed$seed 2>/dev/null | grep "^asmc")
  set -- $out
  ell=$(grep "^ellipse," runs/layer-$n-seed$seed/suite.csv | head -1)
  IFS=, read -ra E <<< "$ell"
  # columns: case,category,kind,origin,obstacles,blocked,controller,collision,min_clearance_m,...,rmse_x_m(16),rmse_y_m(17),rmse_theta_rad(18)
  printf "| %s | %s | %s | %s | %s | %s | %.4f / %.4f / %.4f | %.3f | %s |\n" "$n" "$3" "$4" "$6" "$(echo $7 | cut -d/ -f1,2)" "$8" "${E[15]}" "${E[16]}" "${E[17]}" "${E[8]}" "${E[7]}"
done
