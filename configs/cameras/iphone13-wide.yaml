# Apple iPhone 13, main ("wide") rear camera, 12 MP.
# The focal length is the PHYSICAL one (5.1 mm), not the 35 mm-equivalent 26 mm that the seed
# thesis used with 1.7 um pixels (which makes its PSFs about 5x too long).
name: iphone13-wide
focal_length_mm: 5.1
pixel_size_mm: 0.0017        # the seed's value (Listing 10)
sensor_size: [3024, 4032]    # (H, W) of a full-resolution landscape photo
# IMU (device) axes to camera (OpenCV: x right, y down, z forward) axes, for the phone held in
# landscape with its top to the left (the sensor's native orientation). iOS device axes: x
# towards the right edge in portrait (up, in this pose) -> camera -y; y towards the top of the
# phone (left, in this pose) -> camera -x; z out of the screen -> camera -z (the rear camera
# looks out of the back). A proper rotation (det +1).
cam_R_imu:
  - [0.0, -1.0, 0.0]
  - [-1.0, 0.0, 0.0]
  - [0.0, 0.0, -1.0]
readout_time: 0.0            # rolling-shutter readout, s (unknown for this sensor: 0 = global)
time_offset: 0.0             # s added to camera times to find them on the IMU log's clock
gyro_scale: 1.0              # factor on the gyro rates (w_cam = gyro_scale * cam_R_imu @ w_imu); fitted by `torchdeblur calibrate`
gyro_smoothing: 0.002307     # scipy UnivariateSpline s, the seed's iPhone 13 values
accel_smoothing: 0.0782
