spacing: .nan
