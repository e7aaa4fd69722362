"""The commands' pipelines as library functions: simulate, train, validate, assess,
reproduce, emulate. Each writes a complete output folder and returns its result."""
