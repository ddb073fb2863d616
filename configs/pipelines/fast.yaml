# Fast: one Wiener solve per region, a looser field tolerance (fewer regions).
name: fast
method: wiener
method_options: {}
grid: null
integrator: so3
max_step: 0.5
translation_threshold: 0.25
field_tolerance: 1.0
blur_threshold: 0.5
time_budget: 10        # seconds of deconvolution by the plan's estimate; the plan keeps the most accurate field within it
memory_budget: null     # GiB; null = half the memory available when it starts
