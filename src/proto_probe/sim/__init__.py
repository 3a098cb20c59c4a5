"""The reference controller simulator: `state` (pure behaviour), `faults` (injected defects),
`server` (the asyncio TCP shell and `running_sim`)."""
