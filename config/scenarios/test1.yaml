# Test 1 (Table 3): a large pure translation; the camera starts 0.8 m from the plate.
name: test1
camera: sim
plate: {width_m: 0.10, height_m: 0.10}
initial_px: [[322, 492], [322, 592], [222, 592], [222, 492]]
desired_px: [[712, 312], [712, 712], [312, 712], [312, 312]]
gains: {kp: 0.9, ks: 0.01}
