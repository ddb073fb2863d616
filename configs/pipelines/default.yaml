# The default pipeline: the plan chooses the grid; SO(3) integration; the best measured default
# deconvolver: hyper-Laplacian, +2.4 dB over Richardson-Lucy in less time (README).
name: default
method: hyper_laplacian
method_options: {}
grid: null               # null = the plan's coarsest grid within field_tolerance
integrator: so3
max_step: 0.25           # px between path samples
translation_threshold: 0.1
field_tolerance: 0.25     # px RMS (plan.FIELD_TOLERANCE: measured in scripts/error_vs_runtime.py)
blur_threshold: 0.5
time_budget: 60        # seconds of deconvolution by the plan's estimate; the plan keeps the most accurate field within it
memory_budget: null     # GiB; null = half the memory available when it starts
