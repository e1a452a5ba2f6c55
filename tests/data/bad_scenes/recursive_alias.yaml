objects: &loop [*loop]
