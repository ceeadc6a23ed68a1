# The app's sources, relative to firmware/: one list for every build that uses them
# (the cf2 Kbuild below, the host library of the test suite, a CMake/SITL build).
#
#   AM_LAW_SOURCES   the law, the packet receiver, the servo mapping: plain C, no firmware
#                    header (host gcc or any firmware tree)
#   AM_APP_SOURCES   the glue to the firmware (app task, out-of-tree controller, params, logs)
#   AM_CF2_SOURCES   cf2 hardware only (the servo timers)
#   AM_SITL_SOURCES  what a software-in-the-loop build uses instead of AM_CF2_SOURCES
#   AM_INCLUDE_DIRS  include directories (the generated header's directory is the build's:
#                    AM_GENERATED_DIR, written by tools/gen_config.py from config/vehicle.yaml)
AM_LAW_SOURCES := src/law/am_control.c src/law/am_params.c src/law/am_rx.c src/law/am_servo.c
AM_APP_SOURCES := src/app/am_app.c src/app/am_controller.c
AM_CF2_SOURCES := src/app/am_servo_pwm_cf2.c
AM_SITL_SOURCES := src/app/am_servo_pwm_sitl.c
AM_INCLUDE_DIRS := src/law src/app
AM_CONFIG_HEADER := am_vehicle_config.h
