"""The zenoh bus: sessions on loopback, key expressions, the message codec and the nodes
(simulator, case orchestrator, policies) that run a case as separate processes."""
