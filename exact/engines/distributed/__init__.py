"""The sequence graph sharded over workers (Ray), summed exactly."""
