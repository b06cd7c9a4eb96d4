"""Talking to a UR controller, or to the emulator standing in for one.

Protocol and clients: `rtde_protocol` (wire format), `rtde_client`, `dashboard`,
`secondary` (program upload), `pendant` (SFTP), `net` (sockets with timeouts).
Runs: `script_check` (before sending), `follow` (start/end detection),
`run_log` (labelled CSV), `onsets` (timing report), `upload`, `teach`.
Emulator: `engine` (what it executes), `emulator` (clock and state),
`emulator_servers` (ports 30002, 30004, 29999). CLI: `commands`.
"""
