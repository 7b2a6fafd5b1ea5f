#!/usr/bin/env bash
# The paper-scale runs, one job after another on one GPU.
#
#   benchmarks/paper_runs.sh JOB...                      # e.g. friction ant-expert table-B.1
#   RUNS=runs/paper DATA=data BUDGET=560 benchmarks/paper_runs.sh friction mass
#   DRY_RUN=1 benchmarks/paper_runs.sh all               # print the commands, run nothing
#   TABLE_OPTIONS="--iterations 2000" RUNS=runs/short benchmarks/paper_runs.sh table-B.1
#
# Jobs: friction friction-box-wall mass mass-ablations
#       ant-expert cheetah-data ant-data maze-data metaworld-data reachability-T
#       table-<NAME> (NAME as `jaxthesis table`: 2.1 2.2 2.3 2.4 B.1 B.2 B.3 B.4 fig2.2)
#       check-precision check-determinism check-gpu-physics failure-replay bench-pushing
#       bench-dt-methods bench-dt-profile bench-dt-peers, or `all` for every one in that order.
# Jobs run in sequence, never side by side: sharing one H100 slowed each training 5-12x.
# Every run resumes where it stopped and a finished one is skipped, so the same command
# continues an interrupted sequence.
# TABLE_OPTIONS (optional) are added to every `jaxthesis table` command (shortened runs: keep
# them in their own RUNS, since a table reuses the finished runs it finds).
# MASS_PARTS (optional): "halves" (default) or "job", how the mass sweeps split into programs
# (mass_parts below).
# BUDGET (seconds, optional) bounds the whole sequence: each job is stopped when it runs out
# (it resumes next time) and no job starts with less than a minute left.
set -u
RUNS=${RUNS:-runs/paper}
DATA=${DATA:-data}
JAXTHESIS=${JAXTHESIS:-jaxthesis}
START=$(date +%s)

resume() { [ -f "$1/config.json" ] && echo --resume; }
# finished DIR: whether the run in DIR has finished (it is then not run again)
finished() { [ -f "$1/metrics.json" ] && echo "== $1: finished"; }

job() {  # job NAME COMMAND...: run COMMAND under what is left of BUDGET
  local name=$1; shift
  if [ -n "${DRY_RUN:-}" ]; then echo "$*"; return 0; fi
  local limit=()
  if [ -n "${BUDGET:-}" ]; then
    local left=$(( BUDGET - ($(date +%s) - START) ))
    if [ "$left" -lt 60 ]; then echo "== $name: skipped, ${left} s of the budget left"; return 0; fi
    limit=(timeout -k 10 "$left")
  fi
  echo "== $name $(date +%T): $*"
  "${limit[@]}" "$@"
  echo "== $name: exit status $? at $(date +%T)"
}

# pushing_part JOB NAME OPTIONS...: one part of a paper-scale pushing sweep, in $RUNS/NAME,
# checkpointed after every chunk (a chunk takes 12-14 s on an H100), so that a budget's end
# loses at most one
pushing_part() {
  local name=$1 out=$RUNS/$2; shift 2
  finished "$out" && return 0
  job "$name" $JAXTHESIS pushing "$@" --num-envs 200 --unroll-length 20 --num-iterations 250 \
    --checkpoint-every 1 --out "$out" $(resume "$out")
}

# pushing_merge NAME PART...: $RUNS/NAME from the finished parts $RUNS/PART (once)
pushing_merge() {
  local out=$RUNS/$1 part; shift
  finished "$out" && return 0
  if [ -z "${DRY_RUN:-}" ]; then
    for part in "$@"; do
      [ -f "$RUNS/$part/metrics.json" ] || { echo "== $out: waits for $RUNS/$part"; return 0; }
    done
  fi
  job "merge $1" $JAXTHESIS pushing-merge "${@/#/$RUNS/}" --out "$out"
}

# mass_parts JOB NAME REWARD...: the rewards on the ten configurations of section 1.6.2, as
# MASS_PARTS says: "halves" (the default), one part per reward and half of the configurations
# (5 agents, whose checkpoint carries to the next session), merged into $RUNS/NAME; or "job",
# the whole of $RUNS/NAME as one program (2 rewards: 20 agents, 2.5 times the env steps per GPU
# second, 17 min of an H100 as measured on 2026-12-22, but its checkpoint is too big to carry, so
# it must finish on one warm machine). Then figure 1.5's four variants, once both jobs finished.
mass_parts() {
  local job_name=$1 name=$2 reward half parts=(); shift 2
  local configurations=(0 2 3 4 5 7 12 13 14 15)
  case ${MASS_PARTS:-halves} in halves|job) ;;
    *) echo "paper_runs.sh: MASS_PARTS is '$MASS_PARTS'; expected halves or job" >&2; return 2 ;;
  esac
  if [ "${MASS_PARTS:-halves}" = job ]; then
    pushing_part "$job_name" "$name" --task mass --reward "$@" \
      --configurations "${configurations[@]}"
  else
    for reward in "$@"; do
      for half in "${configurations[*]:0:5}" "${configurations[*]:5}"; do
        pushing_part "$job_name" "$name-$reward-${half%% *}" --task mass --reward "$reward" \
          --configurations $half
        parts+=("$name-$reward-${half%% *}")
      done
    done
    pushing_merge "$name" "${parts[@]}"
  fi
  pushing_merge mass-four-rewards mass mass-ablations
}

run_job() {
  case $1 in
    # A pushing sweep trains in parts of 6 agents or fewer, merged once all have finished
    # (`jaxthesis pushing-merge`): a part needs less of one device session than the whole
    # sweep, and its checkpoint (6.5 MB an agent) can be carried to the next one.
    friction) pushing_part "$1" friction-basic --task friction --reward basic physics \
          --seeds 1 4 8
        pushing_part "$1" friction-ablations --task friction \
          --reward physics-fixed-bound robot-energy --seeds 1 4 8
        pushing_merge friction friction-basic friction-ablations ;;
    # the friction sweep's first part with eq. (1.16)'s pinned-box trap closed (a departure:
    # a box touching a wall is a collision; benchmarks/RESULTS.md, the repeat at 12/8)
    friction-box-wall) pushing_part "$1" friction-box-wall --task friction \
          --reward basic physics --seeds 1 4 8 --box-wall-collides ;;
    # mass: figure 1.7's comparison (20 agents); mass-ablations: figure 1.5's other two variants
    # (MASS_PARTS=job: each as one program)
    mass) mass_parts "$1" mass basic physics ;;
    mass-ablations) mass_parts "$1" mass-ablations physics-fixed-bound robot-energy ;;
    ant-expert) finished "$RUNS/ant-expert" || job "$1" $JAXTHESIS expert --suite ant-direction \
        --checkpoint-every 1 --out "$RUNS/ant-expert" $(resume "$RUNS/ant-expert") ;;
    cheetah-data) for quality in expert medium random; do
        job "$1" $JAXTHESIS data make cheetah-velocity --quality $quality --data-dir "$DATA"
      done ;;
    ant-data) job "$1" $JAXTHESIS data make ant-direction --data-dir "$DATA" ;;
    maze-data) job "$1" $JAXTHESIS data make maze2d --data-dir "$DATA" ;;
    # figures 3.5-3.6's rows: the negatives at walk length T, N = 153,600 / T walks (the same
    # environment steps); minutes each, on the CPU too
    reachability-T) local walk t n out
      for walk in "153600 1" "9600 16" "600 256" "150 1024"; do
        read -r t n <<< "$walk"; out=$RUNS/reachability-T$t
        finished "$out" || job "$1" $JAXTHESIS reachability --T "$t" --N "$n" --C 16 1 \
          --negatives px py uniform --seeds 0 1 2 --out "$out" $(resume "$out")
      done ;;
    # CPU work on the device's 16 cores, by the 2-core machine's worker time: 3.6-8.4 min per ML1
    # suite, about 60 min for ML10, more than a session's device time (benchmarks/RESULTS.md)
    metaworld-data) for suite in ml1-reach ml1-push ml1-pick-place ml10; do
        job "$1" $JAXTHESIS data make $suite --data-dir "$DATA"
      done ;;
    table-*) job "$1" $JAXTHESIS table "${1#table-}" --data-dir "$DATA" --out "$RUNS/tables" \
        ${TABLE_OPTIONS:-} ;;
    # does the GPU's default matmul precision (TF32) tip the friction box? (benchmarks/RESULTS.md)
    check-precision) for precision in default highest; do
        job "$1" python benchmarks/pushing_solver_check.py --settings 12/4 \
          --random-envs 2048 --random-steps 400 --matmul-precision $precision
        finished "$RUNS/precision-$precision" || job "$1" $JAXTHESIS pushing --task friction \
          --reward basic physics --seeds 1 --num-envs 200 --unroll-length 20 --num-iterations 25 \
          --matmul-precision $precision --out "$RUNS/precision-$precision" \
          $(resume "$RUNS/precision-$precision")
      done ;;
    # is GPU training repeatable with XLA's deterministic ops, and how much slower? (two runs
    # with them and one without, of a short friction training; benchmarks/RESULTS.md)
    check-determinism) local short=(--task friction --reward basic physics --seeds 1
        --num-envs 200 --unroll-length 20 --num-iterations 25)
      for run in deterministic-1 deterministic-2; do
        finished "$RUNS/$run" || job "$1" env XLA_FLAGS=--xla_gpu_deterministic_ops=true \
          $JAXTHESIS pushing "${short[@]}" --out "$RUNS/$run" $(resume "$RUNS/$run")
      done
      finished "$RUNS/default-ops" || job "$1" $JAXTHESIS pushing "${short[@]}" \
        --out "$RUNS/default-ops" $(resume "$RUNS/default-ops")
      job "$1" cmp "$RUNS/deterministic-1/metrics.jsonl" "$RUNS/deterministic-2/metrics.jsonl" ;;
    # what else tips the box on the GPU: TF32 in cuBLAS / cuSOLVER (the Newton step's Cholesky
    # and triangular solves, which no matmul precision reaches), a solver that stops early
    # (tolerance 0 runs every iteration), or too few solver iterations? (On an H200: too few
    # line-search iterations; 12/8 is the default since. benchmarks/RESULTS.md)
    check-gpu-physics)
      job "$1" env NVIDIA_TF32_OVERRIDE=0 python benchmarks/pushing_solver_check.py \
        --settings 12/4 --random-envs 2048 --random-steps 400
      job "$1" python benchmarks/pushing_solver_check.py --settings 12/4/240/0 12/8 16/32 \
        --random-envs 2048 --random-steps 400 ;;
    # does a GPU failure (a box tipped or thrown) repeat from its onset, on the GPU and on the
    # same machine's CPU?
    failure-replay) job "$1" python benchmarks/pushing_failure_replay.py record \
        "$RUNS/failures.npz" --envs 2048 --steps 400
      job "$1" python benchmarks/pushing_failure_replay.py replay "$RUNS/failures.npz"
      job "$1" env JAX_PLATFORMS=cpu python benchmarks/pushing_failure_replay.py replay \
        "$RUNS/failures.npz" ;;
    bench-pushing) job "$1" python benchmarks/pushing_throughput.py --tasks friction mass \
        --batch-sizes 4096 16384 --iterations 3 --repeats 1 ;;
    # one program per method (a table's runs) against the five methods x 3 seeds in one program
    bench-dt-methods) for suite in maze2d cheetah-velocity; do
        job "$1" python benchmarks/dt_train_step.py --suite $suite --methods-row \
          --methods-seeds 3 --no-peer --eval-suites --chunk 50 --repeats 1
      done ;;
    # what bounds the plain-DT step: variants of it and its heaviest kernels
    bench-dt-profile) job "$1" python benchmarks/dt_profile.py ;;
    # our training rows beside Hugging Face's model, eager and under torch.compile
    bench-dt-peers) job "$1" python benchmarks/dt_train_step.py --eval-suites --chunk 500 \
        --repeats 2 ;;
    *) echo "paper_runs.sh: unknown job '$1' (see the header of $0)" >&2; return 2 ;;
  esac
}

ALL="friction friction-box-wall mass mass-ablations \
ant-expert cheetah-data ant-data maze-data metaworld-data reachability-T table-B.1 table-B.2 \
table-2.1 table-2.2 table-fig2.2 table-2.3 table-2.4 table-B.3 table-B.4 check-precision \
check-determinism check-gpu-physics failure-replay bench-pushing bench-dt-methods \
bench-dt-profile bench-dt-peers"
[ $# -gt 0 ] || { sed -n "2,/^set -u/p" "$0" | grep "^#"; exit 2; }
for name in "$@"; do
  [ "$name" = all ] && set -- $ALL && break
done
for name in "$@"; do run_job "$name" || exit $?; done
