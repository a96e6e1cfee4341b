"""Examples of offboard's controller in one's own MAVLink loop (docs/library.md); importable by the tests."""
