"""Expert demonstrations and DAgger episodes as LeRobot datasets: ``record`` writes them,
``schema`` checks what is read."""
