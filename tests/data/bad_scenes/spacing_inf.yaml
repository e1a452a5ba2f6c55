spacing: .inf
