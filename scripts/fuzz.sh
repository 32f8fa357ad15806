#!/usr/bin/env bash
# Run every spfc fuzz target for a bounded time, one after the other.
#
#   scripts/fuzz.sh [SECONDS_PER_TARGET] [TARGET...]     (default 30 s, all targets)
#
# Seeds each corpus in fuzz/corpus/<target>/ from the real captures in $SPFC_CAPTURES
# (default: hal/tests/data, the captures the repository carries) and from the repository's config/
# files; the seeds are copied at run time, never committed. A crash stops the script with
# libFuzzer's exit status; the input is in fuzz/artifacts/<target>/.
#
# Environment: SPFC_CAPTURES (captures dir), FUZZ_NICE (nice level, default 19),
# FUZZ_RSS_MB (libFuzzer -rss_limit_mb, default 2048), FUZZ_JOBS_ARGS (extra libFuzzer args).
# Without a nightly toolchain and cargo-fuzz it prints "skipped" and exits 0.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
secs="${1:-30}"
shift || true
captures="${SPFC_CAPTURES:-$repo/hal/tests/data}"
nice_level="${FUZZ_NICE:-19}"
rss="${FUZZ_RSS_MB:-2048}"

ALL_TARGETS=(natnet_frame natnet_modeldef natnet_sender oi_stream oi_command
  peer_message peer_path peer_sealed probe config formation path_file scenario latency_log)
if [ "$#" -gt 0 ]; then targets=("$@"); else targets=("${ALL_TARGETS[@]}"); fi

if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
  echo "fuzz: skipped: needs nightly + cargo-fuzz (rustup toolchain install nightly; cargo install cargo-fuzz)"
  exit 0
fi
case "$secs" in '' | *[!0-9]*) echo "fuzz: SECONDS_PER_TARGET must be a whole number, got '$secs'" >&2; exit 2 ;; esac

corpus="$repo/fuzz/corpus"
# Write one seed: seed <target> <name> <bytes from stdin>.
seed() { mkdir -p "$corpus/$1"; cat >"$corpus/$1/seed-$2"; }
# A capture with one prefix byte per NatNet version (index into spfc_fuzz::VERSIONS).
versioned() {
  local target=$1 file=$2 v
  for v in 0 1 2 3 4 5; do
    { printf "\\x$(printf %02x "$v")"; cat "$file"; } | seed "$target" "v$v-$(basename "$file")"
  done
}

if [ -d "$captures/natnet" ]; then
  for f in "$captures"/natnet/*.bin; do
    case "$(basename "$f")" in
      *frameofdata*) versioned natnet_frame "$f" ;;
      *modeldef_*) versioned natnet_modeldef "$f" ;;
    esac
    seed natnet_sender "$(basename "$f")" <"$f"
  done
else
  echo "fuzz: no captures at $captures (set SPFC_CAPTURES); NatNet and OI corpora start unseeded" >&2
fi
if [ -d "$captures/oi" ]; then
  for f in "$captures"/oi/*.bin; do
    n=$(wc -c <"$f")
    [ "$n" -le 255 ] || continue
    len="\\x$(printf %02x "$n")"
    # Create 2, any frame; and Create 2 expecting the 29, 13 stream of the captures.
    { printf '\x01\x00'; printf "$len"; cat "$f"; } | seed oi_stream "any-$(basename "$f")"
    { printf '\x03\x02\x1d\x0d'; printf "$len"; cat "$f"; } | seed oi_stream "exp-$(basename "$f")"
  done
fi
# What the driver sends: Start, Safe, Stream [29 13], Drive Direct, Pause/Resume, Query List.
printf '\x01\x80\x83\x94\x02\x1d\x0d\x91\x00\xc8\xff\x38\x96\x00\x95\x02\x07\x13' | seed oi_command create2-session
printf '\x00\x80\x83\x89\x00\xc8\x80\x00\x8e\x06' | seed oi_command create1-session
# Probe request and reply headers (magic "SPFP", version 1, kind 1/2), 32 bytes each.
{ printf 'SPFP\x01\x01\x00\x00'; head -c 24 /dev/zero; } | seed probe request
{ printf 'SPFP\x01\x02\x00\x00'; head -c 24 /dev/zero; } | seed probe reply
# Sealed peer datagrams: state (kind selector 0) with status READY; path with the hash fixed.
{ printf '\x00\x01\x00\x01\x00\x00\x00'; head -c 48 /dev/zero; } | seed peer_sealed state
{ printf '\x03\x01\x00'; head -c 40 /dev/zero; printf '\x00\x00\x00\x00\x00\x00\x00\x40'; head -c 8 /dev/zero; } | seed peer_sealed path
# Version 2: a 100-byte state message; the shortest plan (no segment, signature).
{ printf 'SPFC\x02\x01'; head -c 94 /dev/zero; } | seed peer_message zero-state
{ printf 'SPFC\x02\x02'; head -c 114 /dev/zero; } | seed peer_path zero-path
for f in "$repo"/config/*.toml "$repo"/config/*/agent*.toml; do
  [ -f "$f" ] && seed config "$(basename "$(dirname "$f")")-$(basename "$f")" <"$f"
done
for f in "$repo"/config/scenarios/*.toml; do
  [ -f "$f" ] && seed scenario "$(basename "$f")" <"$f"
done
for f in "$repo"/config/*/formation.toml; do
  [ -f "$f" ] && seed formation "$(basename "$(dirname "$f")")" <"$f"
done
printf 'start = [0.0, 0.0, 90.0]\n[[segment]]\nkind = "line"\nlength = 2.0\n[[segment]]\nkind = "left"\nlength = 1.5708\nradius = 0.5\n[[segment]]\nkind = "right"\nlength = 0.5\nradius = 1e-3\n' \
  | seed path_file doc-example

# Latency logs: the committed loopback log, and its first intervals (a small, fast seed).
if [ -f "$repo/docs/results/latency-loopback.hlog" ]; then
  seed latency_log loopback <"$repo/docs/results/latency-loopback.hlog"
  head -n 12 "$repo/docs/results/latency-loopback.hlog" | seed latency_log loopback-head
fi

# The scenario target writes each input to a file; keep those under fuzz/target and remove them.
export SPFC_FUZZ_TMP="$repo/fuzz/target/fuzz-tmp"
trap 'rm -rf "$SPFC_FUZZ_TMP"' EXIT

cd "$repo/fuzz"
for t in "${targets[@]}"; do
  mkdir -p "$corpus/$t"
  dict=()
  [ -f "$repo/fuzz/dict/$t.dict" ] && dict=("-dict=$repo/fuzz/dict/$t.dict")
  echo "fuzz: $t for ${secs}s"
  # -O: release with debug assertions, as cargo-fuzz recommends; a crash exits non-zero.
  set +e +o pipefail
  # shellcheck disable=SC2086
  nice -n "$nice_level" cargo +nightly fuzz run -O "$t" "$corpus/$t" -- \
    -max_total_time="$secs" -rss_limit_mb="$rss" -print_final_stats=1 "${dict[@]}" ${FUZZ_JOBS_ARGS:-} \
    2>&1 | grep -E --line-buffered '^(#[0-9]+[[:space:]]+DONE|Done [0-9]+ runs|stat::|INFO: -max_total_time|==[0-9]+==|SUMMARY|thread .* panicked|artifact_prefix|Test unit written|panicked at)' \
  # cargo fuzz's own exit status decides, not grep's.
  rc=${PIPESTATUS[0]}
  set -e -o pipefail
  if [ "$rc" -ne 0 ]; then
    echo "fuzz: $t FAILED (exit $rc); reproducer in fuzz/artifacts/$t/" >&2
    exit "$rc"
  fi
done
echo "fuzz: all ${#targets[@]} targets ran ${secs}s each without a crash"
