# Central-perspective cameras. Focal length and pixel size as the paper gives them;
# the focal length in pixels is f_m / pixel_m.
sim:
  # Table 2: the simulation studies (Tests 1-4).
  focal_m: 0.008
  pixel_m: [1.0e-5, 1.0e-5]
  principal_px: [512, 512]
  size_px: [1024, 1024]
webcam:
  # Table 5: the Logitech webcam of the experiments (Tests 5-6).
  focal_m: 0.004
  pixel_m: [2.8e-6, 2.8e-6]
  principal_px: [512, 288]
  size_px: [1024, 576]
