# A generic smartphone main camera: 1/2.55" 12 MP sensor, 26 mm-equivalent lens.
# Camera and IMU axes assumed aligned (identity cam_R_imu), global shutter, interpolating splines.
name: generic
focal_length_mm: 4.2
pixel_size_mm: 0.0014
sensor_size: [3000, 4000]
cam_R_imu: null
readout_time: 0.0
time_offset: 0.0
gyro_scale: 1.0
gyro_smoothing: 0.0
accel_smoothing: 0.0
