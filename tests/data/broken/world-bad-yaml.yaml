# expect: world-bad-yaml.yaml: line 5: invalid YAML
version: 1
bounds: {min_m: [0, 0, 0], max_m: [10, 10, 2.5]}
obstacles: [ {id: a, box: {min_m: [2, 0, 0]
