#!/bin/bash
# Detection figures of two eval binaries (BIN/eval-A, BIN/eval-B) over the three anatomies and the
# given seeds, 4 episodes each: cmp_det.sh A B SEED...
A=$1; B=$2; shift 2
for a in coronary carotid renal; do for s in "$@"; do
 for b in $A $B; do
  ${BIN:-/tmp/bin}/eval-$b --anatomy $a --episodes 4 --seed $s --json 2>/dev/null | tail -1 | python3 -c "import json,sys; d=json.loads(sys.stdin.read()); print('$a s$s $b', d['frames'], 'det %.4f cw %.4f sysdet %.4f syscw %.4f e2med %.3f e2p95 %.2f e3 %.2f f1 %.3f full %.2f' % (d['detection_rate'], d['confident_wrong_rate'], d['system_detection_rate'], d['system_confident_wrong_rate'], d['tip_error_mm_median'], d['tip_error_mm_p95'], d['tip_error_3d_mm_median'], d['wire_f1'], d['full_frame_ms_median']))"
 done
done; done
