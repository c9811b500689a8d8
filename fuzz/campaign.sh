#!/usr/bin/env bash
# The long fuzz campaign of the robustness issue: each parsing/validation target for 10 million
# executions, the API-sequence and inference targets for 31 minutes each. One core; about 80
# minutes in all here.
#   bash fuzz/campaign.sh [runs] [inference_seconds]   (log: fuzz/campaign.log)
set -uo pipefail
cd "$(dirname "$0")"
runs=${1:-10000000}
secs=${2:-1860}
[ -d corpus ] || bash make_corpus.sh
log=campaign.log
: > "$log"
for t in blob_header config_json safetensors_parse signed_blob mp4_video; do
  echo "== $t: -runs=$runs" | tee -a "$log"
  # (mp4_video: rav1d 1.1 leaks 48 bytes per picture inside its C API, see .ci/run)
  leaks=1; [ "$t" = mp4_video ] && leaks=0
  ASAN_OPTIONS=detect_leaks=$leaks cargo +nightly fuzz run -O "$t" "corpus/$t" -- -runs="$runs" -max_len=16384 -rss_limit_mb=4096 -detect_leaks=$leaks -print_final_stats=1 2>&1 \
    | grep -E "DONE|stat::|panicked|ERROR|deadly|Test unit" | tee -a "$log"
done
echo "== policy_schedule: -max_total_time=$secs (no sanitizer: API call sequences on a real policy)" | tee -a "$log"
cargo +nightly fuzz run -O -s none policy_schedule corpus/policy_schedule -- -max_total_time="$secs" -max_len=4096 -rss_limit_mb=4096 -timeout=600 -print_final_stats=1 2>&1 \
  | grep -E "DONE|stat::|panicked|ERROR|deadly|Test unit" | tee -a "$log"
echo "== policy_inference: -max_total_time=$secs (no sanitizer: each run re-checksums a 45 MB blob and runs a chunk)" | tee -a "$log"
cargo +nightly fuzz run -O -s none policy_inference corpus/policy_inference -- -max_total_time="$secs" -max_len=16384 -rss_limit_mb=8192 -timeout=600 -print_final_stats=1 2>&1 \
  | grep -E "DONE|stat::|panicked|ERROR|deadly|Test unit" | tee -a "$log"
echo "== campaign finished $(date -u)" | tee -a "$log"
