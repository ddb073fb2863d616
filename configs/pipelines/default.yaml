# The default pipeline: the plan chooses the grid; SO(3) integration; the best measured default
# deconvolver: hyper-Laplacian, +2.4 dB over Richardson-Lucy in less time (README).
name: default
method: hyper_laplacian
method_options: {}
# A photo (restore with PhotoInfo, or linear=True): Richardson-Lucy, 30 iterations, saturation
# mask, total-variation weight from the effective noise (regularisation.RL_TV_SCALE). On
# scripts/realism.py's scene (JPEG 85 / 95, ISO 200 / 1600, clipped lamps; input 14.6 dB) the
# hyper-Laplacian reached 20.9-21.3 dB with the true PSF at its best noise level (19.2 with
# its operator solver) and +2.5 dB at best with the 20%-short gyro; this 23.6-24.3 dB and
# +3.7-3.8 dB (scripts/results/realism.md), in less than half the time.
photo_method: richardson_lucy
# Its multiscale start (issue 32): coarse levels from the kernels' support (0 below 64 px: short
# blur gets 30 plain iterations as before; 1 for 64-127 px, 2 for 128-255, 3 from 256), 30
# iterations at the coarsest, 15 at each finer one, then 20 at full resolution (30 without coarse
# levels). scripts/results/long_blur_study.md: on 1080p and 12 MP photos with 130-300 px of real
# shake it reaches 300 plain iterations' quality in the time of 30.
photo_method_options:
  levels: auto
  num_iter: auto
grid: null               # null = the plan's coarsest grid within field_tolerance
integrator: so3
max_step: 0.25           # px between path samples
translation_threshold: 0.1
field_tolerance: 0.25     # px RMS (plan.FIELD_TOLERANCE: measured in scripts/error_vs_runtime.py)
blur_threshold: 0.5
time_budget: 30        # seconds of deconvolution by the plan's estimate; the plan keeps the most accurate field within it
                       # (scripts/bench_engine.py's 12 MP restore, a tensor: 1x1 at 19.9x its FFT floor on
                       # 2026-12-15 (floor 1.19 s); 2x2 at 43.4x, +3.35 dB, on a faster machine on 2026-12-18
                       # (floor 0.55 s), where 30 s is 55 floors: a budget in seconds is not one in floors;
                       # since the hyper-Laplacian reuses its arrays, 1x1 at 13.5x or 2x2 at 30.2x, 2026-12-19)
memory_budget: null     # GiB; null = half the memory available when it starts
