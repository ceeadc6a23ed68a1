# The aerial_manipulator vehicle app: an out-of-tree app for the Crazyflie firmware.
#
#   make -C firmware CRAZYFLIE_BASE=/path/to/crazyflie-firmware     -> firmware/build/cf2.bin
#
# Before the firmware's build, tools/gen_config.py writes build/generated/am_vehicle_config.h
# from config/vehicle.yaml (rewritten only when its text changes, so a changed number
# rebuilds the app). Warnings are errors (the firmware's -Werror and ours). See
# docs/firmware.md for flashing, pins and params.

CRAZYFLIE_BASE ?= $(error set CRAZYFLIE_BASE to a crazyflie-firmware tree)
OOT := $(CURDIR)
OOT_CONFIG := $(OOT)/app-config
VEHICLE_YAML ?= $(abspath $(OOT)/../config/vehicle.yaml)
PYTHON ?= python3
AM_GENERATED_DIR := $(OOT)/build/generated
EXTRA_CFLAGS += -I$(AM_GENERATED_DIR)

all: am_prepare

# The firmware's version step reads build_info.json from the build folder when the tree
# has no git (see ../shared/third_party/README.md).
.PHONY: am_prepare
am_prepare:
	@mkdir -p $(OOT)/build
	$(PYTHON) $(OOT)/tools/gen_config.py $(VEHICLE_YAML) $(AM_GENERATED_DIR)/am_vehicle_config.h
	@if [ ! -d $(CRAZYFLIE_BASE)/.git ] && [ -f $(CRAZYFLIE_BASE)/build_info.json ]; then \
		cp -u $(CRAZYFLIE_BASE)/build_info.json $(OOT)/build/build_info.json; fi

include $(CRAZYFLIE_BASE)/tools/make/oot.mk
