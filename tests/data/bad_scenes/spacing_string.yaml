spacing: abc
