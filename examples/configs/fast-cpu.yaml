# tls-assist: the fastest measured setting for a 2-core CPU without int8 dot products (AVX2 / AVX-512 without VNNI).
#   tls-assist run --config examples/configs/fast-cpu.yaml ...     (or tls-assist serve --config ...)
# Every other key keeps its default (`tls-assist config --yaml` lists them all).
#
# The stitched panorama is seen coarse-to-fine on the 7-bit int8 build by default already
# (detection.panorama_focus_imgsz: 640, detection.int8: auto; on a 2-core AMD EPYC, Zen 3, AVX2, no VNNI, the
# detection stage 36.9-54.0 ms; README, Speed). This file adds, for single frames on that CPU:
# - the int8 build (on the held-out town lights >= 15 px 0.972 / 0.971 against float's 0.991 / 0.990);
# - coarse-to-fine for every frame longer than 640 px, e.g. a single 1200x900 front view (frames side by side,
#   objects at the trained scale: lights >= 15 px 0.991 / 0.990 -> 0.981 / 0.972; 10-15 px recall 0.734 ->
#   0.641 of 64 with the real heads pasted in).
# On CPUs with VNNI or AMX the int8 build is the default already and the first line changes nothing.
detection:
  # the 7-bit int8 build on CPUs without int8 dot products (its int16 sums cannot saturate); "auto" = float there
  int8: always
  # frames longer than 640 px seen shrunk to 640 first, small proposals at full resolution (coarse-to-fine)
  focus_imgsz: 640
