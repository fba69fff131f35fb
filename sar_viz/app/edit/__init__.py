"""Edit mode: planning a mission in the browser.

- `editing`: the edit state and its validation through the scenario loader (no viser);
- `picking`: where a click lands, on an item or on the terrain estimate (no viser);
- `live`: wind zones a click drops into the running mission (no viser);
- `keepout`: where the loader refuses things by distance to a start, as discs (no viser);
- `widgets`, `drawing`, `saving`: the Edit folder's controls, the `/edit/` scene nodes, and
  `Save scenario` (into the server's save folder) / `Open scenario`;
- `panel`: the `Editor`, which applies the edit commands (`app.commands`) on the tick thread
  with these.
"""
