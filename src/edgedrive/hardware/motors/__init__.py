"""Motor drivers on a PCA9685 PWM board, without ROS.

* :mod:`.pca9685`: the chip's registers over a Linux I2C bus (``smbus2``), or over the
  simulated board of :mod:`.sim_board` (``bus: sim:PATH``) for dry runs and tests;
* :mod:`.calibration`: the YAML files the drivers read and ``edgedrive calibrate`` writes;
* :mod:`.car`: a Donkey-class car (steering servo and ESC);
* :mod:`.diff`: a JetBot-class differential drive (TB6612 H-bridges on the PCA9685);
* :mod:`.neutral`: the one-shot stop a launcher writes when a driver process died.
"""
