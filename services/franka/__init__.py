"""franka: the arm contract on a Franka robot through pylibfranka (docs/hardware.md)."""
