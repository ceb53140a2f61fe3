#!/bin/sh
# The generated C step of the prismatic robot observer (Sec. 5.2: LS+DREM, RK4, dt = 1e-4)
# against the CasADi-generated C step of the same loop, compiled with the same flags and run
# side by side in one run. Usage:
#
#   benches/codegen_vs_casadi.sh [STEPS]        (default 100000 = 10 s at dt = 1e-4)
#
# Environment: GPEBO (the gpebo binary; default target/release/gpebo, else target/debug/gpebo),
# PEER (default /work/shared/peers/casadi-robot-rk4), CC (default gcc), ROUNDS (default 3).
# What each step contains:
#   gpebo:  observer (xi, the 7 varying entries of Phi) + LS+DREM estimator (warm-started
#           Jacobi) + theta_hat, x_hat: one call of obs_step; the inputs come from a table.
#   CasADi: the same observer and estimator with all 25 entries of Phi, a cold 5-sweep Jacobi
#           per right-hand side, PLUS the plant (4 states) and the PD controller.
set -eu
ROOT=$(cd "$(dirname "$0")/.." && pwd)
PEER=${PEER:-/work/shared/peers/casadi-robot-rk4}
CC=${CC:-gcc}
STEPS=${1:-100000}
ROUNDS=${ROUNDS:-3}
if [ -z "${GPEBO:-}" ]; then
    if [ -x "$ROOT/target/release/gpebo" ]; then GPEBO=$ROOT/target/release/gpebo; else GPEBO=$ROOT/target/debug/gpebo; fi
fi
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
SC=$ROOT/scenarios/prismatic_robot.toml
FLAGS="-O3 -march=native"
"$GPEBO" -q codegen "$SC" --lang c --out "$W/f64" --dt 1e-4 --prefix obs --fold-parameters --fold-gains
"$GPEBO" -q codegen "$SC" --lang c --out "$W/f64p" --dt 1e-4 --prefix obs
"$GPEBO" -q codegen "$SC" --lang c --out "$W/f32" --dt 1e-4 --prefix obs --fold-parameters --fold-gains --float f32
for v in f64 f64p f32; do
    $CC $FLAGS -std=c99 -I "$W/$v" "$W/$v/example_main.c" "$W/$v/obs.c" -o "$W/gpebo_$v" -lm
    $CC $FLAGS -std=c99 -fstack-usage -c "$W/$v/obs.c" -o "$W/$v/obs.o"
done
$CC $FLAGS -I "$PEER" "$PEER/driver.c" "$PEER/rk4_step_gen.c" -o "$W/casadi" -lm
echo "compiler: $($CC --version | head -1); flags: $FLAGS; steps: $STEPS"
r=1
while [ $r -le "$ROUNDS" ]; do
    c=$("$W/casadi" "$STEPS" | tr ' ' '\n' | sed -n 's/^us_per_step=//p')
    g=$("$W/gpebo_f64" --bench "$STEPS" | sed -n 's/^us_per_step=//p')
    p=$("$W/gpebo_f64p" --bench "$STEPS" | sed -n 's/^us_per_step=//p')
    s=$("$W/gpebo_f32" --bench "$STEPS" | sed -n 's/^us_per_step=//p')
    echo "round $r: casadi_us_per_step=$c gpebo_f64_folded_us_per_step=$g gpebo_f64_params_us_per_step=$p gpebo_f32_folded_us_per_step=$s"
    r=$((r + 1))
done
echo "code size (text bytes of obs.o) and stack use (-fstack-usage):"
for v in f64 f64p f32; do
    size "$W/$v/obs.o" | awk -v v="$v" 'NR==2 {print "  " v ": text=" $1 " data=" $2 " bss=" $3}'
    sed 's/^/    /' "$W/$v/obs.su"
done
