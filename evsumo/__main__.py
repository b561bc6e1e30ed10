from evsumo.cli import main

raise SystemExit(main())
