# expect: world-nan.yaml: obstacles[0].box.max_m[0]: must be a finite number
version: 1
bounds: {min_m: [0, 0, 0], max_m: [10, 10, 2.5]}
obstacles:
  - {id: a, box: {min_m: [2, 0, 0], max_m: [.nan, 6, 2.5]}}
