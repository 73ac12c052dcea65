# expect: world-box-inverted.yaml: obstacles[1].box.max_m: must be greater than min_m (axis y
version: 1
bounds: {min_m: [0, 0, 0], max_m: [10, 10, 2.5]}
obstacles:
  - {id: a, box: {min_m: [2, 0, 0], max_m: [2.2, 6, 2.5]}}
  - {id: b, box: {min_m: [4, 6, 0], max_m: [4.2, 5, 2.5]}}
