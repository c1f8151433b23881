"""`robofish console`: driving a robot, or its emulator, over the console link (docs/console_link.md)."""
