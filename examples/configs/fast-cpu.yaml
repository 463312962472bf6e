# tls-assist: the fastest measured setting for a 2-core CPU without int8 dot products (AVX2 / AVX-512 without VNNI).
#   tls-assist run --config examples/configs/fast-cpu.yaml ...     (or tls-assist serve --config ...)
# Every other key keeps its default (`tls-assist config --yaml` lists them all).
#
# Measured on a 2-core AMD EPYC (Zen 3, AVX2, no VNNI), LMDrive's three cameras stitched into the 720x1280
# panorama (tls-assist bench; README, Speed): detection stage 42.5-57.2 ms against 103.6-141.8 ms for the
# defaults, end to end 49.4-68.1 against 111.4-151.9 ms. The price, on the held-out town: one light false alarm
# more from the int8 build (lights >= 15 px 0.972 / 0.943 against 0.981 / 0.953), and on panorama-wide frames
# some light precision and many of the smallest lights from coarse-to-fine (frames side by side: lights >= 15 px
# 0.953 / 0.934; 10-15 px recall 0.750 -> 0.531 with the real heads pasted in). On CPUs with VNNI or AMX the
# int8 build is the default already and the first line changes nothing.
detection:
  # the 7-bit int8 build on CPUs without int8 dot products (its int16 sums cannot saturate); "auto" = float there
  int8: always
  # frames longer than 640 px seen shrunk to 640 first, small proposals at full resolution (coarse-to-fine)
  focus_imgsz: 640
