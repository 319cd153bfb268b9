# all_seaing color_segmentation ranges for the generated sample scenario (workbench.sim):
# name: [h_min, h_max, s_min, s_max, v_min, v_max] in OpenCV HSV (H 0..179, S and V 0..255).
# Measured on the rendered images' object pixels (instance masks): crates H 13..16,
# S >= 104, V 61..121; persons (blue clothes) H 106..113, S >= 76, V 51..87 (1st..99th
# percentiles); the grey room has S <= 35 at its 99th percentile.
box: [8, 22, 90, 255, 40, 255]
person: [100, 120, 70, 255, 30, 255]
