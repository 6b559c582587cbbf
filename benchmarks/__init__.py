"""Performance measurements (not pass/fail tests); run with ``make bench``."""
