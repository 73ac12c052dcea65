# expect: world-unknown-key.yaml: obstacles[0].colour: unknown key
version: 1
bounds: {min_m: [0, 0, 0], max_m: [10, 10, 2.5]}
obstacles:
  - {id: a, box: {min_m: [2, 0, 0], max_m: [2.2, 6, 2.5]}, colour: red}
