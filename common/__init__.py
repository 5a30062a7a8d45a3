"""What more than one oda process needs: wire format, Zenoh set-up, keys, the Q-network, the CLI."""
