"""Runs on disk: headless runs (`runner`, with its `progress` bar and `stop` signals), run
directories (`rundir`, `metrics_csv`, `plots`; every figure's sizes and formats: `figures`),
the state log a replay reads (`statelog`, `replay`), a steered run's commands (`steering`,
`command_log`), file helpers (`files`) and the static export's folder (`export`); `report`
keeps the names it held before the split."""
