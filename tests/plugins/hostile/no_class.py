"""A module with no controller in it."""

GAIN = 1.0


class Helper:
    def compute(self):
        return GAIN
