from evsumo.cli.main import main

raise SystemExit(main())
