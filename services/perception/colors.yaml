# Color dictionary for the book classes (OpenCV 8-bit HSV: H 0..179, S and V 0..255).
# Red wraps around hue 0, so it has two ranges. The saturation floor keeps the grey shelf
# and the white-ish walls out; the value floor keeps shadows out. Adding a class = adding an entry.
classes:
  R:
    ranges:
      - {lower: [0, 120, 40], upper: [10, 255, 255]}
      - {lower: [170, 120, 40], upper: [179, 255, 255]}
    display_bgr: [40, 40, 220]
  G:
    ranges:
      - {lower: [45, 120, 40], upper: [85, 255, 255]}
    display_bgr: [60, 180, 40]
  B:
    ranges:
      - {lower: [100, 120, 40], upper: [130, 255, 255]}
    display_bgr: [220, 60, 30]
min_blob_area: 400      # px; a 3.5 cm x 20 cm spine at 0.5 m covers ~8000 px
opening_kernel: 5
closing_kernel: 7
interior_erosion: 7
