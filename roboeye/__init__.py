"""roboeye: hand-eye coordination for low-cost robot arms."""

__version__ = "0.1.0"
