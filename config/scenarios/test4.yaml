# Test 4 (Table 3): the features start near the image corner; PD-SMC loses them.
name: test4
camera: sim
plate: {width_m: 0.10, height_m: 0.10}
initial_px: [[779, 49], [846, 118], [777, 173], [709, 102]]
desired_px: [[712, 312], [712, 712], [312, 712], [312, 312]]
gains: {kp: 0.9, ks: 0.01}
