"""The reactor: its learning data, training stages (VAEs, FDM, policy, IGSL) and online synthesis."""
