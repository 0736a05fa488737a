"""gainbench: gain optimisation and design workbench for PD+ robot-manipulator controllers."""

__version__ = "0.1.0"
