name: roadsim        # closed-loop backend
