# The thesis as printed, for comparison: its per-axis integrator, a fixed 3x4 grid (its 4x3
# "patches"), scikit-image's unsupervised Wiener-Hunt on the whole image once per PSF and a
# hard-edged stitch. (Its focal-length mix-up and H/W confusion are NOT reproduced.)
name: seed
method: unsupervised_wiener
method_options: {}
spatial: seed
grid: [3, 4]
integrator: seed
max_step: 0.25
translation_threshold: 0.1
field_tolerance: 0.5
blur_threshold: 0.0
time_budget: null      # no time limit
memory_budget: null     # GiB; null = half the memory available when it starts
