# Test 2 (Table 3): a 60 degree roll about the optical axis at 0.25 m.
name: test2
camera: sim
plate: {width_m: 0.10, height_m: 0.10}
initial_px: [[453, 293], [731, 453], [571, 731], [293, 571]]
desired_px: [[672, 352], [672, 672], [352, 672], [352, 352]]
gains: {kp: 0.9, ks: 0.01}
