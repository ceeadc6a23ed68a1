"""Domain errors: every one names what was wrong. All are ValueError subclasses."""


class AerialManipulatorError(ValueError):
    """Base of this package's domain errors."""


class ConfigError(AerialManipulatorError):
    """A vehicle or node configuration value is missing, unknown, mistyped or out of range."""


class InputError(AerialManipulatorError):
    """A numeric input (state, command, measurement) is non-finite or has the wrong shape."""


class StartupError(AerialManipulatorError):
    """A controller or estimator refuses to start; the message says why."""
