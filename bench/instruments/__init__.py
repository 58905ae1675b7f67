"""The emulated instruments: ordinary port implementations (contracts.ports) with the bench's
device models behind them, sharing one EmulatedWorld."""
