# expect: empty.yaml: top level must be a mapping, got empty
