"""Denso b-CAP: the packet codec and its id/HRESULT tables, a client, the arm session, and a controller emulator."""
