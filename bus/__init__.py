"""The bus: the typed message contract, its codec, key expressions and Zenoh session helpers."""
