# expect: world-infinite.yaml: bounds.max_m[2]: must be a finite number
version: 1
bounds: {min_m: [0, 0, 0], max_m: [10, 10, .inf]}
obstacles: []
