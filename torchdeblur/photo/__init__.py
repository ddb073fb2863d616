"""What a photo brings: reading and encoding files with their EXIF, colour (linear light), sensor
noise, and how the deconvolvers' weights follow the measured noise.

Modules: :mod:`~torchdeblur.photo.io`, :mod:`~torchdeblur.photo.color`,
:mod:`~torchdeblur.photo.noise`, :mod:`~torchdeblur.photo.regularisation`.
"""
