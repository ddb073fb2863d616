# Quality: the sparse-gradient prior, a tight field tolerance and dense path sampling.
name: quality
method: hyper_laplacian
method_options: {}
grid: null
integrator: so3
max_step: 0.125
translation_threshold: 0.05
field_tolerance: 0.25
blur_threshold: 0.25
time_budget: null      # no time limit
memory_budget: null     # GiB; null = half the memory available when it starts
