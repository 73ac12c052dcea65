# expect: world-wrong-type.yaml: obstacles[0].box.min_m[1]: must be a number, got str
version: 1
bounds: {min_m: [0, 0, 0], max_m: [10, 10, 2.5]}
obstacles:
  - {id: a, box: {min_m: [2, "zero", 0], max_m: [2.2, 6, 2.5]}}
